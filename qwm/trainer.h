#pragma once
// The online training loop (`qwm train`) of the state tasks (evaluation: qwm/evaluator.h; the run
// folder it writes: qwm/run_folder.h).
//
// Checkpoints are written at the end of the episode that crosses each train.checkpoint_every
// boundary, and a run stops at the first episode end at or after train.env_steps: so a checkpoint
// always sits on an episode boundary and `--resume` continues exactly where the run stood (replay, optimisers,
// temperature, RNG, counters, episode seeds), giving the same metrics as an uninterrupted run.
// Evaluation happens at every multiple of train.eval_every over fixed seeded episodes; it runs on
// its own seeded generator, so evaluating never changes the training stream. The folder, counters,
// checkpoint schedule, rows and progress are a RunSession's (qwm/run/run_session.h).
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "envs/env.h"
#include "qwm/agent.h"
#include "qwm/evaluator.h"  // EnvFactory, EvalResult, evaluate
#include "qwm/learning_curves.h"  // MetricRow, read_metrics
#include "qwm/replay.h"
#include "qwm/run_config.h"
#include "qwm/run/run_session.h"  // TrainSummary
#include "qwm/run_folder.h"

namespace qwm {

class ProcessGroup;

// envs::make_env(task) with the run's horizon (0 = the task default).
std::unique_ptr<envs::Env> make_task_env(const std::string& task, int horizon, bool dense_reward = false);
// The state vector of an observation: obs_keys concatenated ([S] float). reach1d ignores the keys
// and uses its only entry "state".
std::vector<float> observation_vector(const envs::Observation& obs, const std::vector<std::string>& keys);

// One real transition as the trainer stores it (for tests / inspection).
struct Transition {
  std::vector<float> obs, action, next_obs;
  double reward = 0;
  bool terminated = false, truncated = false;
};

struct TrainOptions {
  EnvFactory make_env;              // empty: make_task_env with the config's task, horizon and reward
  bool resume = false;              // continue <runs_dir>/<name> from its checkpoint
  std::optional<Batch> demos;       // tests: demos in memory instead of replay.offline_data
  std::vector<int64_t> demo_lengths;  // their episodes' lengths, in order (empty: not linked; tdmpc2 needs them)
  std::function<void(const Transition&)> on_env_step;  // sees every real transition
  std::function<void(const ReplayBuffer&)> on_finish;  // sees the replay at the end
  // Several processes (qwm/actor_learner.h): rank 0 learns, the others act. Null: one process.
  ProcessGroup* group = nullptr;
};

// With options.group, rank 0 runs the loop on its actors' steps (its on_env_step sees what it
// stores) and every other rank is an actor (its on_env_step sees what it sends; its summary counts
// only its own env steps).
TrainSummary train(const RunConfig& config, const TrainOptions& options = {});

// The agent of a run folder, loaded from its checkpoint `checkpoint` (latest, best or eval-N:
// qwm/run_folder.h) with config.yaml plus `overrides`. Throws a one-line error for a bad name and a
// missing, corrupt or mismatched checkpoint.
struct LoadedRun {
  RunConfig config;
  std::unique_ptr<Agent> agent;
  int64_t state_dim = 0, action_dim = 0;
};
LoadedRun load_run_agent(const std::string& run_dir, const std::vector<std::string>& overrides = {},
                         const std::string& checkpoint = "latest");

}  // namespace qwm
