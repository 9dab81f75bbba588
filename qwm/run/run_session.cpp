#include "qwm/run/run_session.h"

#include <filesystem>

namespace fs = std::filesystem;

namespace qwm {
namespace {

// Whether (before, after] holds a multiple of `every`: one loop step of several envs can cross one.
bool crossed_multiple(int64_t before, int64_t after, int64_t every) { return every > 0 && before / every != after / every; }

}  // namespace

RunSession::RunSession(const RunConfig& config, RunKind kind)
    : config_(config),
      kind_(kind),
      run_dir_((fs::path(config.runs_dir) / config.run_name()).string()),
      kept_(run_dir_, kind, config.train.keep_checkpoints) {}

RunSession::~RunSession() = default;

void RunSession::open(bool resume, const ReadBody& read_body) {
  std::vector<double> recent_success;  // the train_success_recent window of a resumed run
  if (resume) {
    const auto counters = load_run_checkpoint(run_dir_, kind_, read_body);
    env_steps_ = counters.env_steps;
    updates_ = counters.updates;
    episodes_ = counters.episodes;
    recent_success = counters.recent_success;
    // Rows written after the checkpoint (a run that went on past it) are dropped: the resumed run
    // writes them again.
    truncate_metrics_after(run_dir_, env_steps_);
    kept_.resume_at(env_steps_);
  } else {
    start_run_folder(run_dir_, config_);
    cleanup_.emplace(run_dir_);
  }
  next_checkpoint_ = checkpoint_after(env_steps_);
  metrics_ = std::make_unique<RunMetrics>(run_dir_);
  metrics_->set_recent_success(recent_success);
  progress_ = std::make_unique<ProgressLine>(config_.train.progress, config_.train.env_steps, env_steps_, updates_);
}

int64_t RunSession::checkpoint_after(int64_t env_steps) const {
  const int64_t every = config_.train.checkpoint_every;
  return every > 0 ? (env_steps / every + 1) * every : -1;
}

void RunSession::episode_ended(bool success) {
  ++episodes_;
  metrics_->episode_ended(success);
}

void RunSession::after_steps(int64_t steps_before, const Metrics& last_update, const Evaluate& evaluate) {
  const auto& tc = config_.train;
  if (crossed_multiple(steps_before, env_steps_, tc.log_every))
    metrics_->write_training(env_steps_, episodes_, updates_, last_update, *progress_);
  if (crossed_multiple(steps_before, env_steps_, tc.eval_every)) evaluate();
  progress_->update(env_steps_, updates_, last_eval_ ? last_eval_->success_rate : -1, episodes_);
}

void RunSession::record_eval(const EvalResult& result, const WriteBody& write_agent) {
  metrics_->write_eval(env_steps_, result);
  last_eval_ = result;
  kept_.keep({env_steps_, updates_, episodes_, metrics_->recent_success()}, config_, result.success_rate, write_agent);
}

void RunSession::save(const WriteBody& write_body) {
  save_run_checkpoint(run_dir_, kind_, {env_steps_, updates_, episodes_, metrics_->recent_success()}, config_,
                      write_body);
  kept_.checkpointed();
}

void RunSession::checkpoint(const WriteBody& write_body) {
  save(write_body);
  next_checkpoint_ = checkpoint_after(env_steps_);
}

TrainSummary RunSession::finish(const Evaluate& evaluate, const WriteBody& write_body) {
  progress_->finish();
  TrainSummary summary;
  summary.run_dir = run_dir_;
  summary.stopped = env_steps_ < config_.train.env_steps;
  if (config_.train.eval_every == 0 && !summary.stopped) evaluate();
  save(write_body);
  summary.env_steps = env_steps_;
  summary.updates = updates_;
  summary.episodes = episodes_;
  summary.last_eval = last_eval_;
  return summary;
}

}  // namespace qwm
