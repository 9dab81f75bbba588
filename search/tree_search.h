#pragma once
// The batched world-model tree search of docs/search.md: the full tree (beam = 0) and the beam
// (beam = J >= 1). Every depth makes one world-model call, one sampler call and one critic call
// (plus one reward call when a reward model is given) for the whole layer of all environments.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include "search/interfaces.h"
#include "search/params.h"
#include "search/state.h"

namespace qwm::search {

struct SearchResult {
  torch::Tensor action;      // [B, A]: the chosen root candidate of every environment
  torch::Tensor index;       // [B] int64: its position among the root candidates
  torch::Tensor candidates;  // [B, N, A]: the root candidates a_0^n
  torch::Tensor scores;      // [B, N]: the search scores Q_ts(s_0, a_0^n)
  torch::Tensor q;           // [B, N]: the plain Q(s_0, a_0^n) (diagnostics)
  torch::Tensor spread;      // [B, N]: the critic's spread at the root (undefined if it has none)
  torch::Tensor all_nan;     // [B] bool: every score NaN, so index 0 was taken (see docs)
  torch::Tensor visits;      // [B, N] int64: simulations of each candidate (the gumbel planner; else undefined)
};

// The ingredients of one search. Non-owning; `reward` may be null (r = 0).
struct SearchModels {
  ActionSampler* sampler = nullptr;
  WorldModel* world_model = nullptr;
  Critic* critic = nullptr;
  RewardModel* reward = nullptr;

  void check() const;  // throws std::invalid_argument when a required model is missing
};

class TreeSearch {
 public:
  // Validates the parameters and the models (std::invalid_argument on bad input).
  TreeSearch(const SearchParams& params, const SearchModels& models);

  // One decision for each of the B root states (every member [B, ...]). Runs under
  // c10::InferenceMode; all randomness comes from `generator` (same seed, same result).
  // `anchor` [B, A] is the policy's own action, required exactly when params().anchor: it is root
  // candidate 0 and the margin gate measures overrides against it.
  SearchResult search(const State& root, at::Generator& generator,
                      const torch::Tensor& anchor = {}) const;

  const SearchParams& params() const { return params_; }

 private:
  // The search scores [B, N] of the root candidates.
  torch::Tensor full_tree_scores(const State& root, const torch::Tensor& actions,
                                 const torch::Tensor& q0, const torch::Tensor& r0,
                                 at::Generator& generator) const;
  torch::Tensor beam_scores(const State& root, const torch::Tensor& actions,
                            const torch::Tensor& q0, const torch::Tensor& r0,
                            at::Generator& generator) const;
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

}  // namespace qwm::search
