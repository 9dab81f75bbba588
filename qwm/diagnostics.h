#pragma once
// Why does the search pick what it picks? (`qwm diagnose`, docs/search.md "When the search hurts")
//
// Runs evaluation episodes and records every decision: the policy's own evaluation action, the
// search's candidates with the ensemble's mean and std of Q, the search scores, the chosen action
// and whether it overrode the policy. After each episode it adds the realised discounted return
// of every decision (gamma^(T-1-t) on a success, 0 otherwise: the sparse-reward Monte-Carlo value
// of the executed action) and the world model's error along the executed trajectory: from each
// real state s_t the model is rolled d steps with the executed actions and compared with the real
// s_{t+d}, next to copying s_t (the "nothing moves" baseline).
//
// The summary compares how much the critic overrates the actions the search chose over the
// policy (Q - realised return on overrides) with how much it overrates the policy's own actions,
// and raises a flag when the search systematically trusts an overrated critic.
#include <nlohmann/json.hpp>
#include <torch/types.h>

#include <string>
#include <vector>

#include "qwm/evaluator.h"
#include "search/interfaces.h"

namespace qwm {

class QwmPolicy;

struct DecisionRecord {
  int episode = 0, step = 0;
  std::vector<double> policy_action, action;      // act(Eval) of the agent alone; what was executed
  std::vector<std::vector<double>> candidates;   // the search's root candidates (empty: no search)
  std::vector<double> q_mean, q_std, scores;     // per candidate: ensemble mean / std of Q, Q_ts
  int chosen = -1;                                // index among the candidates (-1: no search)
  bool overrode = false;                          // the executed action is not the policy's own
  double q_policy = 0, q_policy_std = 0;          // ensemble mean / std of Q at the policy's action
  double q_chosen = 0, q_chosen_std = 0;          // ... at the executed action
  double realised_return = 0;                     // gamma^(T-1-t) * success of the episode
  bool episode_success = false;
};

struct DiagnoseOptions {
  EvalOptions eval;
  double gamma = 0.99;     // discount of the realised return (the run's train.gamma)
  int wm_depth = 0;        // world-model error horizons 1..wm_depth (0: the search depth, >= 1)
  double flag_gap = 0.1;   // flag when overrides are overrated by this much more than the policy
  int min_overrides = 10;  // ... over at least this many override decisions
  std::string checkpoint = "latest";  // which of the run's checkpoints diagnose_run loads (qwm/run_folder.h)
};

struct DiagnoseReport {
  EvalResult eval;
  bool search_active = false;
  std::vector<DecisionRecord> decisions;
  // Index d - 1 for depth d: mean squared error per state dimension of the world model's d-step
  // open-loop prediction along the executed trajectory, and of copying the state; pair counts.
  std::vector<double> wm_mse, copy_mse;
  std::vector<int64_t> wm_pairs;
  std::vector<double> wm_mse_by_dim, copy_mse_by_dim;  // depth 1, per state dimension

  // Everything aggregated (see docs/search.md for the fields), flags included.
  nlohmann::json summary(const DiagnoseOptions& options) const;
};

// `world_model` may be null (no world-model error is measured).
DiagnoseReport diagnose(QwmPolicy& policy, const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                        search::WorldModel* world_model, const DiagnoseOptions& options);

// A run folder's checkpoint with the search at evaluation ("on") or off ("off"), the run's own
// world model for the error along the trajectory, and the run's gamma.
DiagnoseReport diagnose_run(const std::string& run_dir, const std::string& search,
                            const std::vector<std::string>& overrides, DiagnoseOptions& options);

// DIR/summary.json, DIR/decisions.jsonl (one decision a line) and DIR/margin.png (realised return
// and predicted Q of the executed action against the Q margin of the override), each written
// atomically.
void write_diagnosis(const DiagnoseReport& report, const DiagnoseOptions& options, const std::string& dir);

}  // namespace qwm
