#pragma once
// One online training run's bookkeeping: what the state trainer (qwm/trainer.h) and the pixel
// trainer (qwm/pixel_trainer.h) share (docs/training.md "One run session"). It opens the run
// folder (a new run: config.yaml and metrics.csv, removed again when the run fails before its
// first checkpoint; --resume: the checkpoint's header and counters, metrics.csv and tb/ cut back
// to it), counts env steps, updates and episodes, keeps the checkpoint schedule (a checkpoint is
// due once train.checkpoint_every is crossed; the trainer writes it at the next episode end),
// writes the training rows every train.log_every, asks for an evaluation every train.eval_every
// (and keeps its agent, train.keep_checkpoints), draws the progress line, and ends the run (the final evaluation when eval_every is 0, the last
// checkpoint). A trainer keeps its loop and the body of its checkpoint (agent, replay, ...).
#include <torch/serialize.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

#include "qwm/agent.h"      // Metrics
#include "qwm/evaluator.h"  // EvalResult
#include "qwm/run_config.h"
#include "qwm/run/kept_checkpoints.h"
#include "qwm/run_folder.h"

namespace qwm {

struct TrainSummary {
  std::string run_dir;
  int64_t env_steps = 0, updates = 0, episodes = 0;
  std::optional<EvalResult> last_eval;
  bool stopped = false;  // stop_requested() (qwm/runtime.h) ended it early, checkpointed: resume it
};

class RunSession {
 public:
  using WriteBody = std::function<void(torch::serialize::OutputArchive&)>;
  using ReadBody = std::function<void(torch::serialize::InputArchive&)>;
  using Evaluate = std::function<void()>;  // runs one evaluation and hands it to record_eval

  // <runs_dir>/<name> of `config`; a checkpoint of `kind` (qwm/run_folder.h). Touches no file yet.
  RunSession(const RunConfig& config, RunKind kind);
  RunSession(const RunSession&) = delete;
  RunSession& operator=(const RunSession&) = delete;
  ~RunSession();

  // A new run (resume false) starts the folder; a resumed one reads latest.pt, its body through
  // `read_body`, and drops the metrics rows after it. Then metrics.csv is opened for appending.
  void open(bool resume, const ReadBody& read_body);

  const std::string& run_dir() const { return run_dir_; }
  int64_t env_steps() const { return env_steps_; }
  int64_t updates() const { return updates_; }
  int64_t episodes() const { return episodes_; }
  void count_env_step() { ++env_steps_; }
  void count_updates(int64_t updates) { updates_ += updates; }
  void episode_ended(bool success);  // counts it, and its outcome for train_success_recent
  RunMetrics& metrics() { return *metrics_; }

  // After env steps from `steps_before` to env_steps(): the training rows at each train.log_every
  // multiple crossed, `evaluate` at each train.eval_every multiple crossed, then the progress line.
  void after_steps(int64_t steps_before, const Metrics& last_update, const Evaluate& evaluate);
  // An evaluation's rows in metrics.csv; the summary's last_eval; the evaluated agent (its entries
  // as `write_agent` writes them) kept as train.keep_checkpoints says (qwm/run/kept_checkpoints.h).
  void record_eval(const EvalResult& result, const WriteBody& write_agent);

  // The env steps have crossed the next train.checkpoint_every boundary (never when it is 0).
  bool checkpoint_due() const { return next_checkpoint_ > 0 && env_steps_ >= next_checkpoint_; }
  // Writes latest.pt; the boundary after the current env steps is the next one due.
  void checkpoint(const WriteBody& write_body);

  // The end of the loop: the progress line ends, the final evaluation runs when train.eval_every
  // is 0 and the run reached train.env_steps, and the last checkpoint is written.
  TrainSummary finish(const Evaluate& evaluate, const WriteBody& write_body);

 private:
  void save(const WriteBody& write_body);
  int64_t checkpoint_after(int64_t env_steps) const;  // the next boundary, -1 when none

  const RunConfig& config_;
  const RunKind kind_;
  const std::string run_dir_;
  int64_t env_steps_ = 0, updates_ = 0, episodes_ = 0;
  int64_t next_checkpoint_ = -1;
  std::optional<EvalResult> last_eval_;
  std::unique_ptr<RunMetrics> metrics_;  // opened once the run folder exists
  std::unique_ptr<ProgressLine> progress_;
  std::optional<UnstartedRunCleanup> cleanup_;  // a new run that fails to start leaves nothing
  KeptCheckpoints kept_;
};

}  // namespace qwm
