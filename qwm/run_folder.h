#pragma once
// The run folder both trainers write (qwm/trainer.h for state tasks, qwm/pixel_trainer.h for pixel
// tasks; docs/training.md "Run folders"): <runs_dir>/<name>/ holds config.yaml (the resolved
// config), metrics.csv (long format: env_steps,metric,value), tb/ (the same rows as TensorBoard
// event files, docs/training.md "TensorBoard") and checkpoints/latest.pt.
//
// Files are replaced atomically (models/atomic_file.h); metrics.csv rows are appended and flushed
// before each checkpoint. A checkpoint starts with a header: a magic number naming the kind of run,
// the counters and the recent-success window. Every load checks the magic, so a pixel checkpoint is
// never read as a state one (or a stray .pt as either).
#include <torch/serialize.h>

#include <chrono>
#include <cstdint>
#include <deque>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "qwm/agent.h"      // Metrics
#include "qwm/evaluator.h"  // EvalResult
#include "qwm/progress_printer.h"
#include "qwm/run_config.h"
#include "qwm/tensorboard.h"

namespace qwm {

// Creates the run folder with its resolved config.yaml and a fresh metrics.csv; throws when the
// folder already holds a run (resume it instead).
void start_run_folder(const std::string& run_dir, RunConfig config);
// Made right after start_run_folder: if the run stops (an exception) before its first checkpoint,
// the files start_run_folder wrote are removed again, and the folder too if that empties it, so a
// run that failed to start leaves nothing that a rerun would trip over.
class UnstartedRunCleanup {
 public:
  explicit UnstartedRunCleanup(std::string run_dir) : run_dir_(std::move(run_dir)) {}
  UnstartedRunCleanup(const UnstartedRunCleanup&) = delete;
  UnstartedRunCleanup& operator=(const UnstartedRunCleanup&) = delete;
  ~UnstartedRunCleanup();

 private:
  std::string run_dir_;
};
// Drops metrics.csv rows and tb/ events written after `env_steps` (a resumed run writes them again).
void truncate_metrics_after(const std::string& run_dir, int64_t env_steps);
// <run_dir>/tb: the run's TensorBoard event files, one per process that wrote rows.
std::string tensorboard_dir(const std::string& run_dir);
// The config of an existing run folder (its config.yaml) with `overrides` applied on top; the run
// name and runs_dir are taken from the folder. Throws a clear error for a missing/broken folder.
RunConfig load_run_config_for_resume(const std::string& run_dir, const std::vector<std::string>& overrides);

// The output folder of `qwm train-wm` and `qwm train-vwm`: DIR/checkpoint.pt and DIR/config.yaml.
// Refuses a folder that holds a checkpoint unless resuming, and a resume without one.
struct ModelTrainingFolder {
  std::string checkpoint, saved_config;
  std::vector<std::string> config_files;  // to load: with resume, the saved config.yaml first
};
ModelTrainingFolder open_model_training_folder(const std::string& out, bool resume, const std::string& command,
                                               const std::vector<std::string>& config_files);

// What kind of run a checkpoint belongs to (its magic number).
enum class RunKind : int64_t {
  State = 0x51574D52554E31,  // "QWMRUN1": qwm/trainer.h
  Pixel = 0x51574D50495831,  // "QWMPIX1": qwm/pixel_trainer.h
};

// The header of a run checkpoint: where the run stood.
struct RunCounters {
  int64_t env_steps = 0, updates = 0, episodes = 0;
  std::vector<double> recent_success;  // the train_success_recent window
};

// A run's checkpoints by name: "latest" (checkpoints/latest.pt, what --resume continues), and the
// agents train.keep_checkpoints keeps (qwm/run/kept_checkpoints.h): "best" (checkpoints/best.pt) and
// "eval-<env_steps>" (checkpoints/eval-<env_steps>.pt). `--checkpoint` of qwm eval, export and
// diagnose takes these names.
std::string run_checkpoint_path(const std::string& run_dir, const std::string& which = "latest");
// Throws std::invalid_argument unless `which` is latest, best or eval-<env_steps>.
void check_checkpoint_name(const std::string& which);
// The checkpoints a run folder holds, by name: latest, best, then eval-N by N.
std::vector<std::string> run_checkpoint_names(const std::string& run_dir);
// Writes the header, the config (as text, for inspection) and whatever `write_body` adds, then
// replaces the checkpoint `which` atomically.
void save_run_checkpoint(const std::string& run_dir, RunKind kind, const RunCounters& counters,
                         const RunConfig& config,
                         const std::function<void(torch::serialize::OutputArchive&)>& write_body,
                         const std::string& which = "latest");
// Opens the checkpoint `which`, checks its magic and hands the archive to `read_body` (agent,
// replay, ...). Throws a one-line error for a bad name, a missing, corrupt or other-kind checkpoint,
// and for a body that does not match the run's config.
RunCounters load_run_checkpoint(const std::string& run_dir, RunKind kind,
                                const std::function<void(torch::serialize::InputArchive&)>& read_body,
                                const std::string& which = "latest");

// The rows a run appends to its metrics.csv ("env_steps,metric,value"), and the window of recent
// episode outcomes the training rows report. Every row also goes to a new event file in tb/ (the
// metric as the tag, env_steps as the step; docs/training.md "TensorBoard").
class RunMetrics {
 public:
  explicit RunMetrics(const std::string& run_dir);  // appends
  void write(int64_t env_steps, const std::string& metric, double value);
  void flush();  // throws when a row could not be written (a full disk)
  void episode_ended(bool success);  // the last 20 outcomes make train_success_recent
  // episodes, updates, train_success_recent, the last update's metrics, wall_seconds,
  // updates_per_second, env_steps_per_second.
  void write_training(int64_t env_steps, int64_t episodes, int64_t updates, const Metrics& last_update,
                      const class ProgressLine& progress);
  void write_eval(int64_t env_steps, const EvalResult& result);  // eval_success_rate, its interval, length
  // train.eval_video: a grid of 8 frames spread over one evaluation episode, as the image
  // "eval_frames" in tb/ (nothing when `frames` is empty).
  void write_eval_frames(int64_t env_steps, const std::vector<envs::Image>& frames);
  std::vector<double> recent_success() const { return {recent_.begin(), recent_.end()}; }
  void set_recent_success(const std::vector<double>& outcomes);

 private:
  std::string path_;
  std::ofstream out_;
  tensorboard::EventFileWriter events_;
  std::deque<double> recent_;
};

// The progress bar on stderr (qwm/progress_printer.h): steps, update rate, ETA, last evaluation,
// episodes. The ETA divides the steps left by the rate of the last minute, not of the whole run:
// the update-free start steps run many times faster than the rest.
class ProgressLine {
 public:
  ProgressLine(bool enabled, int64_t total_steps, int64_t steps_at_start, int64_t updates_at_start);
  void update(int64_t env_steps, int64_t updates, double last_eval_success, int64_t episodes);  // < 0: none yet
  void finish();
  double seconds() const;
  double steps_per_second(int64_t env_steps) const;
  double updates_per_second(int64_t updates) const;

 private:
  double recent_steps_per_second(int64_t env_steps) const;
  bool enabled_;
  int64_t total_, steps_at_start_, updates_at_start_;
  std::chrono::steady_clock::time_point started_, last_print_;
  std::deque<std::pair<double, int64_t>> recent_;  // (seconds, env steps), one a second, the last minute
  ProgressPrinter printer_;
};

}  // namespace qwm
