#pragma once
// The online training loop (`qwm train`) and the run folder it writes (evaluation: qwm/evaluator.h).
//
// A run lives in <runs_dir>/<name>/: config.yaml (the resolved config), metrics.csv (long format:
// env_steps,metric,value), checkpoints/latest.pt (atomic: temp file then rename). Checkpoints are
// written at the end of the episode that crosses each train.checkpoint_every boundary, and a run
// stops at the first episode end at or after train.env_steps: so a checkpoint always sits on an
// episode boundary and `--resume` continues exactly where the run stood (replay, optimisers,
// temperature, RNG, counters, episode seeds), giving the same metrics as an uninterrupted run.
// Evaluation happens at every multiple of train.eval_every over fixed seeded episodes; it runs on
// its own seeded generator, so evaluating never changes the training stream.
#include <chrono>
#include <cstdint>
#include <deque>
#include <fstream>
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

namespace qwm {

// "reach1d" -> ReachEnv, else envs::make_env(task). horizon 0 = the task default.
std::unique_ptr<envs::Env> make_task_env(const std::string& task, int horizon);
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
  EnvFactory make_env;              // empty: make_task_env(config.task, config.train.horizon)
  bool resume = false;              // continue <runs_dir>/<name> from its checkpoint
  std::optional<Batch> demos;       // tests: demos in memory instead of replay.offline_data
  std::function<void(const Transition&)> on_env_step;  // sees every real transition
  std::function<void(const ReplayBuffer&)> on_finish;  // sees the replay at the end
};

struct TrainSummary {
  std::string run_dir;
  int64_t env_steps = 0, updates = 0, episodes = 0;
  std::optional<EvalResult> last_eval;
};

TrainSummary train(const RunConfig& config, const TrainOptions& options = {});

// Pieces both trainers (this one and qwm/pixel_trainer.h) share.
// Creates the run folder with its resolved config.yaml and a fresh metrics.csv; throws when the
// folder already holds a run (resume it instead).
void start_run_folder(const std::string& run_dir, RunConfig config);
// Drops metrics.csv rows written after `env_steps` (a resumed run writes them again).
void truncate_metrics_after(const std::string& run_dir, int64_t env_steps);
// The rows a run appends to its metrics.csv ("env_steps,metric,value"), and the window of recent
// episode outcomes the training rows report.
class RunMetrics {
 public:
  explicit RunMetrics(const std::string& run_dir);  // appends
  void write(int64_t env_steps, const std::string& metric, double value);
  void episode_ended(bool success);  // the last 20 outcomes make train_success_recent
  // episodes, updates, train_success_recent, the last update's metrics, wall_seconds,
  // updates_per_second, env_steps_per_second.
  void write_training(int64_t env_steps, int64_t episodes, int64_t updates, const Metrics& last_update,
                      const class ProgressLine& progress);
  void write_eval(int64_t env_steps, const EvalResult& result);  // eval_success_rate, its interval, length
  std::vector<double> recent_success() const { return {recent_.begin(), recent_.end()}; }
  void set_recent_success(const std::vector<double>& outcomes);

 private:
  std::ofstream out_;
  std::deque<double> recent_;
};

// The progress bar on stderr: steps, update rate, ETA, last evaluation, episodes.
class ProgressLine {
 public:
  ProgressLine(bool enabled, int64_t total_steps, int64_t steps_at_start, int64_t updates_at_start);
  void update(int64_t env_steps, int64_t updates, double last_eval_success, int64_t episodes);  // < 0: none yet
  void finish();
  double seconds() const;
  double steps_per_second(int64_t env_steps) const;
  double updates_per_second(int64_t updates) const;

 private:
  bool enabled_;
  int64_t total_, steps_at_start_, updates_at_start_;
  std::chrono::steady_clock::time_point started_, last_print_;
};

// The config of an existing run folder (its config.yaml) with `overrides` applied on top; the run
// name and runs_dir are taken from the folder. Throws a clear error for a missing/broken folder.
RunConfig load_run_config_for_resume(const std::string& run_dir, const std::vector<std::string>& overrides);

// The agent of a run folder, loaded from its latest checkpoint (config.yaml plus `overrides`).
// Throws a one-line error for a missing, corrupt or mismatched checkpoint.
struct LoadedRun {
  RunConfig config;
  std::unique_ptr<Agent> agent;
  int64_t state_dim = 0, action_dim = 0;
};
LoadedRun load_run_agent(const std::string& run_dir, const std::vector<std::string>& overrides = {});

}  // namespace qwm
