#pragma once
// MPPI over QWM's own world model, policy and critic (search.planner = mppi; docs/search.md,
// "Planners"), the planner of TD-MPC2 (Hansen et al. 2024) as batched tensors: every iteration
// evaluates one [B, samples, H, A] tensor of action sequences, each rolled through the world model
// (one sample, k = 1) and scored by
//   G = sum_t discount^t r(s_t, a_t) + discount^H Q(s_H, pi(s_H)),
// r = 0 without a reward model. The sampling distribution (a mean and std per step) is refit to
// the elites, softmax-weighted by exp(temperature (G - max G)), and the first action of one elite
// sequence, drawn by those weights, is executed. The first policy_samples sequences are rollouts
// of the policy itself, fixed across iterations. With episode ids, a row whose episode continues
// starts from its previous mean shifted by one step (the warm start); with centre_on_policy every
// decision starts from the first policy sequence instead.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>
#include <map>

#include "search/interfaces.h"
#include "search/mppi_params.h"
#include "search/planner.h"

namespace qwm::search {

// The network rows of one MPPI decision per root state (no reward model), counted as the tree's
// network_rows (search/tree_search.h) counts them.
int64_t network_rows(const MppiParams& params);
// The samples that make MPPI's network_rows match `tree_rows`, at the params' horizon, iterations
// and policy_samples (rounded down). Throws std::invalid_argument when even one sampled sequence
// per iteration does not fit.
int64_t matched_samples(const MppiParams& params, int64_t tree_rows);

class MppiPlanner : public Planner {
 public:
  // `params.samples` must be resolved (> 0); elites above it are cut to it. `models.world_model`,
  // `sampler` and `critic` are required, `reward` optional. `action_dim` sizes the sampled sequences.
  MppiPlanner(const MppiParams& params, const SearchModels& models, int64_t action_dim);

  // candidates [B, E, A] are the elites' first actions, scores [B, E] their values G, index the
  // elite drawn; q and spread stay undefined. context.anchor replaces the first action of policy
  // sequence 0 (needs policy_samples >= 1); context.explore adds the final std's noise to the action.
  SearchResult plan(const State& root, at::Generator& generator, const PlanContext& context) override;
  void reset() override { previous_mean_.clear(); }

  const MppiParams& params() const { return params_; }
  // The sampling mean [B, H, A] the last decision ended with (what a continuing episode resumes
  // from, shifted by one step).
  const torch::Tensor& last_mean() const { return last_mean_; }

 private:
  // G of every sequence: roots [B * S] (each root repeated S times), actions [B * S, H, A] -> [B * S].
  torch::Tensor sequence_values(const State& roots, const torch::Tensor& actions, at::Generator& generator) const;
  // The policy's own sequences [B, P, H, A].
  torch::Tensor policy_sequences(const State& root, at::Generator& generator) const;
  State step(const State& states, const torch::Tensor& actions, at::Generator& generator) const;
  torch::Tensor sample_one(const State& states, at::Generator& generator) const;  // [M, A]

  MppiParams params_;
  SearchModels models_;
  int64_t action_dim_;
  std::map<int64_t, torch::Tensor> previous_mean_;  // episode -> its last mean [H, A]
  torch::Tensor last_mean_;
};

}  // namespace qwm::search
