#pragma once
// Data-parallel gradients averaged over the ranks as PyTorch's DDP does (docs/distributed.md): the
// parameters go into buckets of about `bucket_bytes`, in reverse order (roughly the order backward
// produces their gradients). A hook on each parameter copies its gradient into its bucket, and a
// bucket's all-reduce starts on the backend's threads as soon as its last gradient is in, while
// backward goes on with the layers below.
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <vector>

namespace qwm {

class ProcessGroup;

class GradientBuckets {
 public:
  GradientBuckets(ProcessGroup& group, std::vector<torch::Tensor> parameters, int64_t bucket_bytes);
  ~GradientBuckets();  // removes the hooks
  GradientBuckets(const GradientBuckets&) = delete;
  GradientBuckets& operator=(const GradientBuckets&) = delete;

  int64_t buckets() const { return static_cast<int64_t>(buckets_.size()); }
  // After backward(): starts the buckets still waiting for a gradient (a parameter without one
  // counts as zero), waits for every all-reduce and sets each parameter's grad to the mean over the
  // ranks. Returns the seconds spent here, the part of the all-reduces that backward did not hide.
  double finish();

 private:
  struct Bucket {
    torch::Tensor buffer;         // the bucket's gradients, flat
    std::vector<size_t> members;  // indices into parameters_
    int64_t waiting = 0;          // gradients not yet in this step
    std::function<void()> wait;   // set once its all-reduce started
  };
  void gradient_ready(size_t parameter, const torch::Tensor& gradient);
  void start(Bucket& bucket);

  ProcessGroup& group_;
  std::vector<torch::Tensor> parameters_;
  std::vector<size_t> bucket_of_, offset_of_;  // per parameter
  std::vector<bool> ready_;                    // per parameter, this step
  std::vector<unsigned> hooks_;
  std::vector<Bucket> buckets_;
};

}  // namespace qwm
