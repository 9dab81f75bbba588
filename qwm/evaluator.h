#pragma once
// Evaluation of a policy over fixed seeded episodes (`qwm eval`, the trainer's periodic evaluation)
// and the paired search-on / search-off comparison (`qwm eval --compare-search`).
//
// Episode i of an evaluation resets with seed + i, so two evaluations with the same options play
// the same initial states: their per-episode outcomes can be compared pair by pair.
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "envs/env.h"

namespace qwm {

class QwmPolicy;
struct RunConfig;

using EnvFactory = std::function<std::unique_ptr<envs::Env>()>;

struct EvalResult {
  int episodes = 0, successes = 0;
  double success_rate = 0, wilson_low = 0, wilson_high = 0, mean_length = 0;
  std::vector<int> episode_success;  // 0 / 1 per episode, in seed order
};

struct EvalOptions {
  int episodes = 50;
  int parallel = 10;             // envs stepped in lockstep, one batched act per step
  uint64_t seed = 1'000'000'007;  // episode i resets with seed + i (the same episodes every time)
  std::string video_dir;          // non-empty: one MP4 per episode
  int video_size = 256;           // per camera, square
  std::vector<std::string> video_cameras = {"agentview"};  // side by side, left to right
};

// What an episode loop shows its observer after every env step of one episode.
struct EpisodeStep {
  int episode = 0;                 // index in seed order
  int step = 0;                    // 0-based step within the episode
  std::vector<float> state;        // the state vector the action was chosen at
  std::vector<double> action;
  envs::StepResult result;
  bool done = false;               // success, terminated, truncated or unstable: the episode ends here
};

// The loop under every evaluation, on whole observations (the pixel tasks use it directly):
// `options.episodes` seeded episodes in waves of `options.parallel` envs stepped in lockstep; `act`
// maps the observations of the live envs to actions [M, A].
struct ObservedStep {
  int episode = 0, step = 0;
  const envs::Observation& obs;  // the observation the action was chosen at
  std::vector<double> action;
  envs::StepResult result;
  bool done = false;
};
using ObservationActor =
    std::function<torch::Tensor(const std::vector<const envs::Observation*>& obs, const std::vector<int>& episodes)>;
EvalResult run_observed_episodes(const EnvFactory& make_env, const EvalOptions& options, const ObservationActor& act,
                                 const std::function<void(const ObservedStep&)>& observe = {});

// The same on state vectors (obs_keys concatenated): `options.episodes` seeded episodes in waves of
// `options.parallel` envs stepped in lockstep. `act` maps the states of the live envs [M, S] to
// actions [M, A] (`episodes` lists whose rows they are); `observe` (may be empty) sees every step.
using BatchActor = std::function<torch::Tensor(const torch::Tensor& states, const std::vector<int>& episodes)>;
EvalResult run_episodes(const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                        const EvalOptions& options, const BatchActor& act,
                        const std::function<void(const EpisodeStep&)>& observe = {});

// run_episodes whose `act` also gets the live envs' simulator states [M, F] float64 (simulator_state
// of each env, qwm/world_model_bounds.h), for a search whose world model is the task's own physics
// (world_model.kind = simulator). The episodes are the same as run_episodes'.
using SimulatorBatchActor = std::function<torch::Tensor(const torch::Tensor& states, const torch::Tensor& simulator_states,
                                                        const std::vector<int>& episodes)>;
EvalResult run_episodes_with_simulator_states(const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                                              const EvalOptions& options, const SimulatorBatchActor& act,
                                              const std::function<void(const EpisodeStep&)>& observe = {});

// Runs the evaluation episodes with the Eval mode of `policy` (with the envs' simulator states when
// policy.needs_simulator_states()). The agent's generator is re-seeded with options.seed for the
// evaluation and restored afterwards.
EvalResult evaluate(QwmPolicy& policy, const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                    const EvalOptions& options);

// Rows of equal length as one float tensor [rows, length].
torch::Tensor stack_rows(const std::vector<std::vector<float>>& rows);

// search: "on" (search.at = eval), "off" (none) or "" (keep the config's); else
// std::invalid_argument.
void apply_search_switch(RunConfig& config, const std::string& search);
// The env of a run's task (its train.horizon), one per call.
EnvFactory task_env_factory(const RunConfig& config);

// Evaluates the checkpoint of a run folder. search: "on" (search at evaluation, needs the run's
// world_model.path), "off", or "" (the run's own search.at).
struct EvalRunOptions {
  EvalOptions eval;
  std::string search;
  std::vector<std::string> overrides;  // applied to the run's config.yaml
  std::string checkpoint = "latest";   // latest, best or eval-<env_steps> (qwm/run_folder.h)
};
EvalResult evaluate_run(const std::string& run_dir, const EvalRunOptions& options);

// A difference of two success rates measured on the same episodes, with the counts of the 2 x 2
// table (a: both succeed, b: only the first, c: only the second, d: neither).
struct PairedDifference {
  int both = 0, first_only = 0, second_only = 0, neither = 0;
  double difference = 0;     // rate(first) - rate(second) = (b - c) / n
  double low = 0, high = 0;  // 95 % interval (Newcombe's hybrid score method for paired data)
};
// first / second: 0-1 outcomes of the same episodes. Throws std::invalid_argument when the sizes
// differ or are zero.
PairedDifference paired_difference(const std::vector<int>& first, const std::vector<int>& second,
                                   double z = 1.96);

// The policy alone against one or more search settings, over the same episode seeds.
struct SearchComparison {
  EvalResult off;
  struct Variant {
    std::vector<std::string> overrides;  // on top of EvalRunOptions::overrides
    // What searched: world_model.kind (learned, identity, simulator), search.planner and search.depth.
    std::string world_model, planner;
    int64_t depth = 0;
    bool searched = true;                // false: the variant sets search.at=none (the policy acts alone)
    EvalResult on;
    PairedDifference difference;         // on - off
  };
  std::vector<Variant> variants;
};
// Evaluates the run with the search off once, then with the search on under each variant's
// overrides (options.search is ignored); a variant that sets search.at=none acts without the search,
// which pairs an acting rule (expo.act_critic) with the default's. The agent is reloaded per
// variant, since a variant may change what the agent builds (expo.proposal, search.critic).
SearchComparison compare_search(const std::string& run_dir, const EvalRunOptions& options,
                                const std::vector<std::vector<std::string>>& variants = {{}});

}  // namespace qwm
