#pragma once
// Scalars regressed as distributions over fixed bins in symlog space, and SimNorm: the output
// pieces of TD-MPC2 (Hansen et al. 2024, after DreamerV3) in docs/models.md, "Two-hot regression
// and SimNorm". A value head outputs `bins` logits; its scalar is symexp of the softmax-expected
// bin; its loss is the cross-entropy against the two-hot encoding of the target.
#include <torch/types.h>

#include <cstdint>

namespace qwm::models {

torch::Tensor symlog(const torch::Tensor& x);  // sign(x) log(1 + |x|)
torch::Tensor symexp(const torch::Tensor& x);  // sign(x) (exp(|x|) - 1), symlog's inverse

struct TwoHot {
  int64_t bins = 101;  // TD-MPC2's 101 bins over [-10, 10] in symlog space (0.2 apart)
  double vmin = -10;
  double vmax = 10;

  double bin_size() const { return (vmax - vmin) / static_cast<double>(bins - 1); }
  // Throws std::invalid_argument unless bins >= 2 and vmin < vmax, both finite.
  void validate() const;
  // x [...] -> [..., bins]: clamp(symlog(x), vmin, vmax) split over its two neighbouring bins in
  // proportion to closeness (sums to 1; x on a bin puts all of it there).
  torch::Tensor encode(const torch::Tensor& x) const;
  // logits [..., bins] -> [...]: symexp of sum_i softmax(logits)_i bin_i.
  torch::Tensor decode(const torch::Tensor& logits) const;
  // -sum_i encode(target)_i log_softmax(logits)_i: logits [..., bins], target [...] -> [...].
  torch::Tensor cross_entropy(const torch::Tensor& logits, const torch::Tensor& target) const;
};

// SimNorm: the last dimension split into groups of `group` entries, each passed through a
// softmax, so every group is a point of the simplex (TD-MPC2's latent states, group 8).
// Throws std::invalid_argument unless group >= 1 divides the last dimension.
torch::Tensor simnorm(const torch::Tensor& x, int64_t group);

}  // namespace qwm::models
