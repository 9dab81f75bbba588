#include "qwm/gradient_buckets.h"

#include <torch/torch.h>

#include <chrono>
#include <stdexcept>
#include <utility>

#include "qwm/distributed.h"

namespace qwm {

GradientBuckets::GradientBuckets(ProcessGroup& group, std::vector<torch::Tensor> parameters, int64_t bucket_bytes)
    : group_(group), parameters_(std::move(parameters)) {
  const size_t n = parameters_.size();
  bucket_of_.resize(n);
  offset_of_.resize(n);
  ready_.assign(n, false);
  std::vector<int64_t> sizes;  // elements per bucket
  for (size_t k = n; k-- > 0;) {
    const auto& p = parameters_[k];
    if (p.scalar_type() != torch::kFloat32) throw std::invalid_argument("GradientBuckets: parameters must be float32");
    if (buckets_.empty() || sizes.back() * 4 >= bucket_bytes) {
      buckets_.emplace_back();
      sizes.push_back(0);
    }
    bucket_of_[k] = buckets_.size() - 1;
    offset_of_[k] = static_cast<size_t>(sizes.back());
    sizes.back() += p.numel();
    buckets_.back().members.push_back(k);
  }
  for (size_t b = 0; b < buckets_.size(); ++b) {
    buckets_[b].buffer = torch::zeros({sizes[b]}, parameters_.front().options().requires_grad(false));
    buckets_[b].waiting = static_cast<int64_t>(buckets_[b].members.size());
  }
  for (size_t k = 0; k < n; ++k)
    hooks_.push_back(parameters_[k].register_hook([this, k](const torch::Tensor& gradient) { gradient_ready(k, gradient); }));
}

GradientBuckets::~GradientBuckets() {
  for (size_t k = 0; k < hooks_.size(); ++k) parameters_[k].remove_hook(hooks_[k]);
}

void GradientBuckets::gradient_ready(size_t k, const torch::Tensor& gradient) {
  if (ready_[k]) throw std::logic_error("GradientBuckets: a parameter's gradient came twice in one backward");
  ready_[k] = true;
  auto& bucket = buckets_[bucket_of_[k]];
  bucket.buffer.narrow(0, static_cast<int64_t>(offset_of_[k]), gradient.numel()).copy_(gradient.reshape({-1}));
  if (--bucket.waiting == 0) start(bucket);
}

void GradientBuckets::start(Bucket& bucket) { bucket.wait = group_.start_all_reduce_sum(bucket.buffer); }

double GradientBuckets::finish() {
  const auto started = std::chrono::steady_clock::now();
  torch::NoGradGuard no_grad;
  for (auto& bucket : buckets_) {
    if (bucket.wait) continue;
    for (size_t k : bucket.members)
      if (!ready_[k]) bucket.buffer.narrow(0, static_cast<int64_t>(offset_of_[k]), parameters_[k].numel()).zero_();
    start(bucket);
  }
  const double world = group_.world_size();
  for (auto& bucket : buckets_) {
    std::exchange(bucket.wait, nullptr)();
    bucket.buffer.div_(world);
    bucket.waiting = static_cast<int64_t>(bucket.members.size());
    for (size_t k : bucket.members) {
      auto& p = parameters_[k];
      const auto mean = bucket.buffer.narrow(0, static_cast<int64_t>(offset_of_[k]), p.numel()).view_as(p);
      if (p.grad().defined()) p.mutable_grad().copy_(mean);
      else p.mutable_grad() = mean.clone();
      ready_[k] = false;
    }
  }
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
}

}  // namespace qwm
