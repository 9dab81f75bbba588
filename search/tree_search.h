#pragma once
// The batched world-model tree search of docs/search.md: the full tree (beam = 0) and the beam
// (beam = J >= 1). Every depth makes one world-model call, one sampler call and one critic call
// (plus one reward call when a reward model is given) for the whole layer of all environments.
// The planner that decides with it (search.planner = tree) is search/tree_planner.h.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>

#include "search/interfaces.h"
#include "search/planner.h"  // SearchModels, SearchResult
#include "search/state.h"
#include "search/tree_params.h"
#include "search/tree_trace.h"

namespace qwm::search {

class TreeSearch {
 public:
  // Validates the parameters and the models (std::invalid_argument on bad input).
  TreeSearch(const SearchParams& params, const SearchModels& models);

  // One decision for each of the B root states (every member [B, ...]). Runs under
  // c10::InferenceMode; all randomness comes from `generator` (same seed, same result).
  // `anchor` [B, A] is the policy's own action, required exactly when params().anchor: it is root
  // candidate 0 and the margin gate measures overrides against it. `trace` (optional) receives the
  // tree the decision built (search/tree_trace.h); the result is the same with or without it.
  SearchResult search(const State& root, at::Generator& generator,
                      const torch::Tensor& anchor = {}, TreeTrace* trace = nullptr) const;

  const SearchParams& params() const { return params_; }

 private:
  // The search scores [B, N] of the root candidates.
  torch::Tensor full_tree_scores(const State& root, const torch::Tensor& actions,
                                 const torch::Tensor& q0, const torch::Tensor& r0,
                                 at::Generator& generator, TreeTrace* trace) const;
  torch::Tensor beam_scores(const State& root, const torch::Tensor& actions,
                            const torch::Tensor& q0, const torch::Tensor& r0,
                            at::Generator& generator, TreeTrace* trace) const;
  // K next states of every row, flattened to [M * K, ...] in (row, k) order.
  State next_states(const State& states, const torch::Tensor& actions,
                    at::Generator& generator) const;
  // Critic (and reward) of `n` actions per state: states [M], actions [M, n, A] -> [M, n].
  torch::Tensor q_values(const State& states, const torch::Tensor& actions) const;
  torch::Tensor rewards(const State& states, const torch::Tensor& actions) const;
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) const;
  // The root candidates [B, N, A]: N samples, or the anchor followed by N - 1 samples.
  torch::Tensor root_candidates(const State& root, const torch::Tensor& anchor,
                                at::Generator& generator) const;

  SearchParams params_;
  SearchModels models_;
};

// The (state, action) rows the sampler, the critic and the world model see in one decision, per
// root state, with no reward model: the unit in which the planners' budgets are matched (MPPI's
// search.mppi.samples = 0, search/mppi.h). `deterministic_world_model`: the search then calls the
// world model with k = 1 when collapse_deterministic is on.
int64_t network_rows(const SearchParams& params, bool deterministic_world_model);

}  // namespace qwm::search
