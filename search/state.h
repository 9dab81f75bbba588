#pragma once
// A search "state": whatever the world model consumes and produces, as a bundle of tensors that
// share their leading batch dimension(s). State-based tasks use one tensor [B, S]; the pixel
// setting uses several (e.g. images [B, C, H, W] and proprioception [B, P]). Every helper acts on
// all members at once along the batch dimensions, so the kernel never looks inside.
#include <torch/types.h>

#include <vector>

namespace qwm::search {

struct State {
  std::vector<torch::Tensor> tensors;

  State() = default;
  explicit State(torch::Tensor tensor);
  explicit State(std::vector<torch::Tensor> members);

  // Size of dimension 0 (the flat batch). Throws std::invalid_argument when empty or when the
  // members disagree on it.
  int64_t batch_size() const;
  // Throws std::invalid_argument unless non-empty, every member defined, and all members share
  // the first `batch_dims` sizes.
  void check(int64_t batch_dims = 1) const;

  // Merges the first `batch_dims` dimensions of every member into one.
  State flatten_batch(int64_t batch_dims) const;
  // Splits dimension 0 of every member into `sizes` (whose product must equal it).
  State unflatten_batch(at::IntArrayRef sizes) const;
  // Each batch row repeated `repeats` times in place (row i becomes rows i*r .. i*r+r-1).
  State repeat_interleave(int64_t repeats) const;
  // Rows `index` (int64 [M]) of dimension 0.
  State index_select(const torch::Tensor& index) const;
  // Rows [start, end) of dimension 0.
  State slice(int64_t start, int64_t end) const;
  // Member-wise concatenation along dimension 0 (all parts must have the same member count).
  static State cat(const std::vector<State>& parts);

  const torch::Tensor& operator[](size_t i) const { return tensors.at(i); }
  size_t size() const { return tensors.size(); }
};

}  // namespace qwm::search
