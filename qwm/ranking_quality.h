#pragma once
// Ranking quality of a world model, measured directly (`qwm diagnose --ranking`; docs/search.md
// "Ranking quality"). The look-ahead helps only if the model orders the root candidates as the
// real physics would, so at states along the agent's own evaluation trajectories this draws N root
// candidates a_i from the search's sampler, steps each in the simulator (the oracle, stepped from
// the env's full state) and in the model, and scores each next state s1 by V(s1), the mean of the
// search's critic Q(s1, a') over draws a' of the sampler at s1 (the same draws for both). Then:
//   - spearman: rank correlation across candidates of V(s1_model) with V(s1_true);
//   - top1: how often the model's best candidate is the true best;
//   - regret: V(s1_true) of the true best minus that of the model's best (what choosing by the
//     model costs, in the critic's units);
//   - difference error: mean |(V_model_i - mean) - (V_true_i - mean)|, beside the true spread;
//   - depth0_spearman: the same correlation for Q(s, a_i), the critic alone (search depth 0);
//   - the model's one-step error on the candidates' next states against copying the state.
// With rollouts > 0 it also judges the critic itself against the truth: each candidate's
// Monte-Carlo return G_i (take a_i in the real env, then act as the agent does; gamma^t at the
// step t the task succeeds within the horizon, else 0; the mean over the rollouts), and the rank
// correlation with G of the critic alone Q(s, a_i), of V(s1) under the simulator (a depth-1
// look-ahead with a perfect model) and of V(s1) under the model, at the states whose candidates'
// returns differ.
#include <ATen/core/Generator.h>

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "qwm/evaluator.h"  // EnvFactory
#include "search/interfaces.h"

namespace qwm {

class Agent;
class SimulatorWorldModel;

struct RankingOptions {
  int episodes = 5;
  int every = 10;          // measure at every `every`-th step of an episode
  int candidates = 0;      // N root candidates (0: the run's search.n)
  int value_draws = 4;     // draws a' of the sampler at s1 for V(s1)
  uint64_t seed = 1'000'000'007;  // episode i resets with seed + i (as qwm eval)
  int rollouts = 0;        // Monte-Carlo rollouts per candidate (0: no returns)
  int rollout_horizon = 100;  // env steps of a rollout, the candidate's own included
  double gamma = 0.99;     // discount of a rollout's success (ranking_of_run: the run's train.gamma)
  // Candidates wider than the policy's own samples: candidate i gets Gaussian noise of std
  // candidate_noise * i / (N - 1) (a ladder from the policy's sample itself to the full std),
  // clamped to [-1, 1]. 0: the sampler's candidates as they are.
  double candidate_noise = 0;
  std::string checkpoint = "latest";  // which of the run's checkpoints ranking_of_run loads (qwm/run_folder.h)
};

struct RankingReport {
  int states = 0, tied_states = 0;  // tied: the true values do not differ (no ranking to get right)
  double spearman = 0, depth0_spearman = 0, top1 = 0, regret = 0;
  double difference_error = 0, true_spread = 0;
  double model_mse = 0, copy_mse = 0;  // per state dimension, next state of each candidate
  // With rollouts: the states whose candidates' returns G differ, and over them the rank
  // correlations with G, the return lost by choosing by the critic alone, and the mean G.
  int return_states = 0;
  double critic_return_spearman = 0, oracle_return_spearman = 0, model_return_spearman = 0;
  double critic_return_regret = 0, mean_return = 0;
  // The returns' own reliability: the rank correlation of the first half of the rollouts' G with
  // the second half's, the most any ranker's correlation with G can be expected to reach.
  double return_split_spearman = 0;
  // With candidate_noise: the rank correlation of G with the ladder's own order (less noise
  // ranked higher), the ranking a critic must at least match to tell the perturbed candidates apart.
  double noise_return_spearman = 0;
  nlohmann::json to_json() const;
};

// Spearman's rank correlation (ties, values equal to 1e-6 relative, take their mean rank); 0 when
// either side has no spread.
double spearman_correlation(const std::vector<double>& a, const std::vector<double>& b);

// candidate_noise's ladder: row i of `candidates` [N, A] plus Gaussian noise of std
// max_std * i / (N - 1), clamped to the action box [-1, 1]; row 0 is returned as it is.
torch::Tensor noise_ladder(const torch::Tensor& candidates, double max_std, at::Generator& g);

// The agent acts alone (ActMode::Eval) on envs from `make_env`; `model` is the world model under
// test, `oracle` steps the truth. Both take states of the oracle's two members.
RankingReport measure_ranking(Agent& agent, search::WorldModel& model, SimulatorWorldModel& oracle,
                              const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                              const RankingOptions& options);

// The same for a run folder's checkpoint: the world model under test is the one its
// world_model.kind names (learned: world_model.path; identity; simulator), the oracle its task's env.
RankingReport ranking_of_run(const std::string& run_dir, const std::vector<std::string>& overrides,
                             RankingOptions options);

}  // namespace qwm
