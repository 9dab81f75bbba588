#pragma once
// The reductions of SearchParams as batched tensor operations (used by TreeSearch), and the root
// selection rule shared by TreeSearch and ReferenceSearch.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include "search/tree_params.h"

namespace qwm::search {

// Reduces `values` over dimension `dim` (removed). NaN anywhere in a reduced group makes the
// result NaN for every kind (a subtree that touched a NaN is unusable, see docs/search.md).
torch::Tensor aggregate(const torch::Tensor& values, int64_t dim, const Aggregation& aggregation);

// combine(V_Q, V_r) of SearchParams: sum, mean or weighted(alpha).
torch::Tensor combine_values(const torch::Tensor& v_q, const torch::Tensor& v_r, Combine combine,
                             double alpha);

// Root choice from scores [B, N]: argmax, or a draw from softmax(scores / temperature). A NaN
// score never wins; ties go to the lowest index. Rows whose scores are all NaN choose index 0
// and are flagged in `all_nan` [B] (bool). Returns the chosen indices [B] (int64).
torch::Tensor select_root(const torch::Tensor& scores, const Selection& selection,
                          at::Generator& generator, torch::Tensor* all_nan = nullptr);

// The anchor gate of SearchParams::margin: index [B] (from select_root) falls back to candidate 0
// unless scores[pick] - scores[0] > margin * sqrt(spread[pick]^2 + spread[0]^2). A NaN anchor
// score never blocks a valid pick. `spread` [B, N] may be undefined when margin is 0; otherwise
// it is an error (std::invalid_argument) naming the missing critic spread.
torch::Tensor gate_override(const torch::Tensor& index, const torch::Tensor& scores,
                            const torch::Tensor& spread, double margin);

}  // namespace qwm::search
