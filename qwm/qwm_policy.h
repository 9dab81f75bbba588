#pragma once
// QWM = any Agent + a frozen world model + a planner: the tree search, MPPI or the Gumbel search
// (search.planner; docs/search.md "Where the search is used", "Planners"). The policy decides per
// call whether the planner chooses the action (search.at: sample, eval, both, none); otherwise the
// agent acts alone. It only ever chooses actions: nothing the world model predicts reaches the
// replay buffer or a TD target (the trainer stores real env transitions only).
#include <torch/types.h>

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "models/dynamics_model.h"
#include "qwm/agent.h"
#include "qwm/evaluator.h"  // EnvFactory
#include "qwm/run_config.h"
#include "qwm/world_model_bounds.h"  // IdentityWorldModel, SimulatorWorldModel
#include "search/planner.h"
#include "search/tree_params.h"

namespace qwm {

// Loads a `qwm train-wm` checkpoint, frozen (eval mode, no gradients) on `device`; checks its
// dims against the task. Throws std::runtime_error naming the file and the mismatch.
// compute_dtype: compute.dtype of its matrix multiplies (DynamicsModelImpl::set_compute_dtype).
models::DynamicsModel load_frozen_world_model(const std::string& path, int64_t state_dim,
                                              int64_t action_dim, const torch::Device& device,
                                              c10::ScalarType compute_dtype = c10::ScalarType::Float);

// One decision and what led to it (`qwm diagnose`).
struct Decision {
  torch::Tensor action;         // [B, A]: what is executed
  torch::Tensor policy_action;  // [B, A]: the agent's own act(mode); undefined unless computed
  std::optional<search::SearchResult> search;  // set when the search chose the action
};

class QwmPolicy {
 public:
  // The planner search.planner names over the agent's search sampler and critic. `world_model`
  // may be null when the search is off or the tree's depth is 0. With the tree, budget_ms > 0
  // makes each decision shrink N, then K and N_leaf, then D, to fit that many milliseconds (search/tree_planner.h);
  // MPPI's samples = 0 is resolved here to match the tree's network rows (search/mppi.h).
  QwmPolicy(Agent& agent, const SearchConfig& search, std::shared_ptr<search::WorldModel> world_model,
            int64_t action_dim);
  // The tree search with these settings.
  QwmPolicy(Agent& agent, const search::SearchParams& params, SearchAt at,
            std::shared_ptr<search::WorldModel> world_model, double budget_ms = 0);

  // obs [B, S] -> actions [B, A]; the search decides when search_active(mode). With
  // search.anchor the agent's own act(mode) is root candidate 0. `episodes` (one per row, or
  // empty) lets a planner carry its plan from step to step of an episode (MPPI's warm start).
  // `simulator_states` [B, F] float64 (simulator_state of each row's env) are the roots' second
  // member for world_model.kind = simulator (needs_simulator_states()); leave them undefined otherwise.
  torch::Tensor act(const torch::Tensor& obs, ActMode mode, const std::vector<int64_t>& episodes = {},
                    const torch::Tensor& simulator_states = {}) {
    return decide(obs, mode, false, episodes, simulator_states).action;
  }
  // act with its evidence. with_policy_action: also compute the agent's own action when the
  // search does not need it (on a copy of the generator's state, so the stream is unchanged and
  // the decisions equal act()'s).
  Decision decide(const torch::Tensor& obs, ActMode mode, bool with_policy_action = false,
                  const std::vector<int64_t>& episodes = {}, const torch::Tensor& simulator_states = {});
  // True when the world model is the simulator oracle: callers pass the envs' simulator states.
  bool needs_simulator_states() const;
  // Forgets what the planner kept across decisions (before and after an evaluation).
  void reset_planner() {
    planner_->reset();
    agent_.reset_plans();
  }
  bool search_active(ActMode mode) const;
  // The tree planner records the tree of every following decision here (null: none; `qwm diagnose
  // --tree`, search/tree_trace.h). Changes no decision.
  void set_tree_trace(search::TreeTrace* trace) { tree_trace_ = trace; }
  int64_t search_calls() const { return search_calls_; }
  Agent& agent() { return agent_; }
  // The world model the planner steps (the identity when the run gave none).
  search::WorldModel& world_model() { return *world_model_; }
  // The configured tree search (with a budget, the decisions may use smaller N and D).
  const search::SearchParams& search_params() const { return params_; }

 private:
  Agent& agent_;
  SearchAt at_;
  search::SearchParams params_;
  std::shared_ptr<search::WorldModel> world_model_;
  std::unique_ptr<search::ActionSampler> sampler_view_;  // the oracle's: the agent's on member 0
  std::unique_ptr<search::Critic> critic_view_;
  std::unique_ptr<search::Planner> planner_;
  int64_t search_calls_ = 0;
  search::TreeTrace* tree_trace_ = nullptr;
};

// Builds the policy of a run from its config: world_model.kind learned loads world_model.path when
// the search needs it (throws a clear error when search.at is not none, depth > 0 and no world model
// is given); identity and simulator need no file. The simulator's env comes from `make_env` (the
// run's factory; empty: task_env_factory(config)).
std::unique_ptr<QwmPolicy> make_policy(const RunConfig& config, Agent& agent, int64_t state_dim,
                                       int64_t action_dim, const EnvFactory& make_env = {});

}  // namespace qwm
