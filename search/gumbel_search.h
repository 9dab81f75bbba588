#pragma once
// EfficientZero V2's sampled Gumbel search (Wang et al. 2024; Shengjiewang-Jason/EfficientZeroV2
// ez/mcts), docs/search.md "Planners", batched over the B root states and run over the four
// ingredients of search/interfaces.h, like the tree search and MPPI.
//   - The root's arms: root_samples draws of the policy; the first policy_samples are kept, the
//     others are widened about the draws' mean by `widen` (EZ-V2 draws them from the policy's
//     Gaussian at 3x its std).
//   - Sequential halving with Gumbel noise (search/sequential_halving.h) spends `simulations` on
//     them. Sampled actions come from the policy itself, so their prior logits are uniform.
//   - One simulation of an arm walks down its subtree to a node never evaluated and evaluates it:
//     s' = world_model(s, a), r(s, a), and V(s') = Q(s', a'), a' one policy draw. A node is expanded
//     with inner_samples policy draws the first time a walk passes it; below the root a child is
//     chosen by Gumbel MuZero's deterministic rule, argmax pi'(c) - N(c) / (1 + sum N) with
//     pi' = softmax(sigma(completed Q)), an unvisited child's Q completed by the node's own V.
//   - The walk's return r_1 + gamma r_2 + ... + gamma^d V is backed up along it; the arm's return is
//     what sequential halving sees.
// A simulation is written in mctx's steps (google-deepmind/mctx): select (with expand on the way),
// evaluate, back up; search/gumbel_search.cpp's SearchTree has one function for each.
// Collecting (context.explore) draws the Gumbel noise when params.noise is on; evaluating uses none.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>

#include "search/gumbel_params.h"
#include "search/planner.h"

namespace qwm::search {

// EfficientZero V2's improved policy over a search's arms, its policy target for one action
// dimension: softmax((c_visit + max N) c_scale q^), q^ the arms' Q completed (an arm never simulated
// takes the mean of the simulated ones). Like the planner's sigma it does not min-max normalise Q
// (docs/search.md, "The Gumbel search"). q, visits [B, m] (a SearchResult's) -> [B, m].
torch::Tensor improved_policy(const torch::Tensor& q, const torch::Tensor& visits, double c_visit, double c_scale);

class GumbelPlanner : public Planner {
 public:
  // `models.sampler`, `world_model` and `critic` are required, `reward` optional.
  GumbelPlanner(const GumbelParams& params, const SearchModels& models);

  // candidates [B, m, A] are the arms, scores [B, m] sequential halving's final scores (-inf for
  // arms halved away), q [B, m] their mean simulated returns, visits [B, m] their simulations,
  // index the chosen arm.
  // context.anchor replaces arm 0.
  SearchResult plan(const State& root, at::Generator& generator, const PlanContext& context) override;

  const GumbelParams& params() const { return params_; }

 private:
  // The arms [B, m, A] (see above); `anchor` [B, A], when defined, replaces arm 0.
  torch::Tensor draw_arms(const State& root, const torch::Tensor& anchor, at::Generator& generator) const;

  GumbelParams params_;
  SearchModels models_;
};

}  // namespace qwm::search
