#pragma once
// Sequential halving with Gumbel noise at a root (Danihelka et al. 2022, "Policy improvement by
// planning with Gumbel"; the root of EfficientZero V2's sampled search; docs/search.md,
// "Sequential halving"), batched over B roots. Each root has m arms (sampled actions) with prior
// logits and Gumbel draws g. The simulation budget n is spent in ceil(log2 m) phases: in each
// phase every remaining arm gets max(1, floor(n / (phases x remaining))) simulations (the last
// phase: what is left of n, shared), then the better half (rounded up) survives by
//   score(a) = g(a) + logits(a) + sigma(q(a)),  sigma(q) = (c_visit + max_b N(b)) c_scale q,
// with q(a) the mean of the arm's simulated values and N the visit counts. The arm with the best
// score among the last ones is chosen.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>
#include <functional>

namespace qwm::search {

struct SequentialHalvingParams {
  int64_t simulations = 32;  // n, the budget per root
  double c_visit = 50;       // EfficientZero V2's sigma constants
  double c_scale = 0.1;
  void validate() const;     // std::invalid_argument naming the field
};

struct HalvingResult {
  torch::Tensor chosen;  // [B] int64: the chosen arm of every root
  torch::Tensor visits;  // [B, m] int64: the simulations each arm got
  torch::Tensor q;       // [B, m]: the mean simulated value of each arm (0 where never visited)
  torch::Tensor score;   // [B, m]: the final g + logits + sigma(q) (-inf for the arms halved away)
};

// One simulation of each listed arm: arms [B, k] int64 -> values [B, k] (row b's arms of root b).
using Simulate = std::function<torch::Tensor(const torch::Tensor& arms)>;

// Gumbel(0, 1) draws of `shape` from `generator`: -log(-log(U)).
torch::Tensor gumbel_noise(at::IntArrayRef shape, const torch::TensorOptions& options, at::Generator& generator);

// logits, gumbel [B, m] (pass zeros for a deterministic halving by logits and values alone).
HalvingResult sequential_halving(const torch::Tensor& logits, const torch::Tensor& gumbel, const Simulate& simulate,
                                 const SequentialHalvingParams& params);

}  // namespace qwm::search
