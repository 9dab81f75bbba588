#include "qwm/run_folder.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "models/atomic_file.h"
#include "models/zip_check.h"
#include "qwm/learning_curves.h"  // read_metrics

namespace fs = std::filesystem;

namespace qwm {

namespace {

torch::Tensor text_tensor(const std::string& text) {
  return torch::from_blob(const_cast<char*>(text.data()), {static_cast<int64_t>(text.size())}, torch::kUInt8).clone();
}

const char* kind_name(int64_t magic) {
  if (magic == static_cast<int64_t>(RunKind::State)) return "state-run";
  if (magic == static_cast<int64_t>(RunKind::Pixel)) return "pixel-run";
  return nullptr;
}

std::ofstream open_for_append(const std::string& path) {
  std::ofstream out(path, std::ios::app);
  if (!out) throw std::runtime_error(fmt::format("cannot append to '{}'", path));
  return out;
}

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const auto s = static_cast<int64_t>(seconds);
  if (s >= 3600) return fmt::format("{}h{:02}m", s / 3600, (s % 3600) / 60);
  if (s >= 60) return fmt::format("{}m{:02}s", s / 60, s % 60);
  return fmt::format("{}s", s);
}

// A resumed run keeps what its checkpoint's shapes follow from: an override may change how long it
// runs or how it searches, not the task, the agent, the observation or the networks.
void reject_changed_structure(const RunConfig& saved, const RunConfig& resumed, const std::string& run_dir) {
  auto check = [&](const char* key, const auto& before, const auto& after) {
    if (before != after)
      throw std::runtime_error(fmt::format("--resume {}: an override changes '{}', which a run keeps from its start "
                                           "(its checkpoint was made with it); start a new run instead",
                                           run_dir, key));
  };
  check("task", saved.task, resumed.task);
  check("agent", saved.agent, resumed.agent);
  check("replay.obs_keys", saved.replay.obs_keys, resumed.replay.obs_keys);
  check("critic", nlohmann::json(saved.critic), nlohmann::json(resumed.critic));
  check("actor", nlohmann::json(saved.actor), nlohmann::json(resumed.actor));
  check("flow", nlohmann::json(saved.flow), nlohmann::json(resumed.flow));
  check("edit", nlohmann::json(saved.edit), nlohmann::json(resumed.edit));
  check("value", nlohmann::json(saved.value), nlohmann::json(resumed.value));
  check("fql.policy", nlohmann::json(saved.fql.policy), nlohmann::json(resumed.fql.policy));
}

}  // namespace

void start_run_folder(const std::string& run_dir, RunConfig config) {
  const fs::path dir(run_dir);
  if (fs::exists(run_checkpoint_path(run_dir)))
    throw std::runtime_error(fmt::format("run folder '{}' already holds a run: pass --resume {} to continue it, "
                                         "or choose another name=",
                                         run_dir, run_dir));
  fs::create_directories(dir);
  write_file_atomically((dir / "config.yaml").string(), dump_run_config(config, true));
  write_file_atomically((dir / "metrics.csv").string(), "env_steps,metric,value\n");
  tensorboard::remove_event_files(tensorboard_dir(run_dir));  // of a run killed before its first checkpoint
}

UnstartedRunCleanup::~UnstartedRunCleanup() {
  if (fs::exists(run_checkpoint_path(run_dir_))) return;
  std::error_code ec;
  for (const char* name : {"config.yaml", "metrics.csv"}) fs::remove(fs::path(run_dir_) / name, ec);
  tensorboard::remove_event_files(tensorboard_dir(run_dir_));
  fs::remove(fs::path(run_dir_) / "checkpoints", ec);  // only when empty
  fs::remove(run_dir_, ec);
}

void truncate_metrics_after(const std::string& run_dir, int64_t env_steps) {
  std::string text = "env_steps,metric,value\n";
  for (const auto& row : read_metrics(run_dir))
    if (row.env_steps <= env_steps) text += fmt::format("{},{},{}\n", row.env_steps, row.metric, row.value);
  write_file_atomically((fs::path(run_dir) / "metrics.csv").string(), text);  // a kill here loses no row
  tensorboard::drop_events_after(tensorboard_dir(run_dir), env_steps);
}

std::string tensorboard_dir(const std::string& run_dir) { return (fs::path(run_dir) / "tb").string(); }

RunConfig load_run_config_for_resume(const std::string& run_dir, const std::vector<std::string>& overrides) {
  const fs::path dir(run_dir);
  const auto config_path = dir / "config.yaml";
  if (!fs::exists(config_path))
    throw std::runtime_error(fmt::format("'{}' is not a run folder: it has no config.yaml", run_dir));
  if (!fs::exists(run_checkpoint_path(run_dir)))
    throw std::runtime_error(fmt::format("run '{}' has no checkpoints/latest.pt to resume from", run_dir));
  auto absolute = fs::absolute(dir).lexically_normal();
  if (absolute.filename().empty()) absolute = absolute.parent_path();
  const std::vector<std::string> location{"name=" + absolute.filename().string(),
                                          "runs_dir=" + absolute.parent_path().string()};
  std::vector<std::string> all = overrides;
  all.insert(all.end(), location.begin(), location.end());
  RunConfig resumed = load_run_config({config_path.string()}, all);
  if (!overrides.empty()) reject_changed_structure(load_run_config({config_path.string()}, location), resumed, run_dir);
  return resumed;
}

ModelTrainingFolder open_model_training_folder(const std::string& out, bool resume, const std::string& command,
                                               const std::vector<std::string>& config_files) {
  ModelTrainingFolder folder;
  folder.checkpoint = (fs::path(out) / "checkpoint.pt").string();
  folder.saved_config = (fs::path(out) / "config.yaml").string();
  if (!resume && fs::exists(folder.checkpoint))
    throw std::runtime_error(
        fmt::format("'{}' already holds a {} run: pass --resume to continue it, or choose another --out", out, command));
  if (resume && !fs::exists(folder.checkpoint))
    throw std::runtime_error(fmt::format("--resume: '{}' holds no {} checkpoint", folder.checkpoint, command));
  if (resume) folder.config_files.push_back(folder.saved_config);
  folder.config_files.insert(folder.config_files.end(), config_files.begin(), config_files.end());
  return folder;
}

std::string run_checkpoint_path(const std::string& run_dir, const std::string& which) {
  return (fs::path(run_dir) / "checkpoints" / (which + ".pt")).string();
}

void check_checkpoint_name(const std::string& which) {
  const bool eval = which.size() > 5 && which.rfind("eval-", 0) == 0 &&
                    which.find_first_not_of("0123456789", 5) == std::string::npos;
  if (which != "latest" && which != "best" && !eval)
    throw std::invalid_argument(fmt::format("--checkpoint {}: use latest, best or eval-<env_steps> (train.keep_checkpoints)", which));
}

std::vector<std::string> run_checkpoint_names(const std::string& run_dir) {
  std::vector<std::string> names;
  std::vector<std::pair<int64_t, std::string>> evals;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(fs::path(run_dir) / "checkpoints", ec)) {
    const auto name = entry.path().stem().string();
    if (entry.path().extension() != ".pt") continue;
    try {
      check_checkpoint_name(name);
    } catch (const std::invalid_argument&) {
      continue;  // best-before.pt and the like are not for reading
    }
    if (name.rfind("eval-", 0) == 0) evals.emplace_back(std::stoll(name.substr(5)), name);
    else names.push_back(name);
  }
  std::sort(names.begin(), names.end(), [](const auto& a, const auto& b) { return a == "latest" || (b != "latest" && a < b); });
  std::sort(evals.begin(), evals.end());
  for (const auto& eval : evals) names.push_back(eval.second);
  return names;
}

void save_run_checkpoint(const std::string& run_dir, RunKind kind, const RunCounters& counters,
                         const RunConfig& config,
                         const std::function<void(torch::serialize::OutputArchive&)>& write_body,
                         const std::string& which) {
  torch::serialize::OutputArchive archive;
  archive.write("meta/magic", torch::tensor(static_cast<int64_t>(kind)));
  archive.write("meta/counters", torch::tensor({counters.env_steps, counters.updates, counters.episodes}, torch::kLong));
  archive.write("meta/recent_success", torch::tensor(counters.recent_success, torch::kFloat64));
  RunConfig copy = config;  // dump_run_config visits the fields by non-const reference
  archive.write("meta/config", text_tensor(dump_run_config(copy)));
  write_body(archive);
  const fs::path path = run_checkpoint_path(run_dir, which);
  fs::create_directories(path.parent_path());
  save_archive_atomically(archive, path.string());
}

RunCounters load_run_checkpoint(const std::string& run_dir, RunKind kind,
                                const std::function<void(torch::serialize::InputArchive&)>& read_body,
                                const std::string& which) {
  check_checkpoint_name(which);
  const auto path = run_checkpoint_path(run_dir, which);
  if (!fs::exists(path) && which == "latest")
    throw std::runtime_error(
        fmt::format("run '{}' has no checkpoint yet ({}): let qwm train write one (train.checkpoint_every)", run_dir, path));
  if (!fs::exists(path)) {
    const auto names = run_checkpoint_names(run_dir);
    throw std::runtime_error(fmt::format("run '{}' has no checkpoint {} ({}); it has {} (train.keep_checkpoints keeps "
                                         "best and eval-<env_steps>)",
                                         run_dir, which, path, names.empty() ? "none" : fmt::format("{}", fmt::join(names, ", "))));
  }
  torch::serialize::InputArchive archive;
  try {
    models::load_checked_archive(archive, path);
  } catch (const models::ZipCheckError& e) {  // our zip check: the first bad entry (docs/reliability.md)
    throw std::runtime_error(
        e.not_a_zip() ? fmt::format("checkpoint {}: corrupt, or not a qwm run checkpoint", e.what())
                      : fmt::format("checkpoint {} (delete it and start a new run, or restore a backup)", e.what()));
  } catch (const std::exception&) {  // c10::Error, and torch::jit::ErrorReport from a damaged code/ record
    throw std::runtime_error(fmt::format(
        "checkpoint '{}' is corrupt or not a qwm run checkpoint (delete it and start a new run, or restore a backup)", path));
  }
  torch::Tensor magic, counters, recent;
  try {
    archive.read("meta/magic", magic);
    archive.read("meta/counters", counters);
  } catch (const c10::Error&) {
    throw std::runtime_error(fmt::format("'{}' is not a qwm run checkpoint (it has no run header)", path));
  }
  const int64_t found = magic.item<int64_t>();
  if (found != static_cast<int64_t>(kind)) {
    const char* found_kind = kind_name(found);
    throw std::runtime_error(found_kind ? fmt::format("'{}' is a {} checkpoint, not a {} one", path, found_kind,
                                                      kind_name(static_cast<int64_t>(kind)))
                                        : fmt::format("'{}' is not a qwm run checkpoint (unknown magic)", path));
  }
  RunCounters out;
  out.env_steps = counters[0].item<int64_t>();
  out.updates = counters[1].item<int64_t>();
  out.episodes = counters[2].item<int64_t>();
  try {  // absent from the first pixel checkpoints: an empty window then
    archive.read("meta/recent_success", recent);
    for (int64_t i = 0; i < recent.numel(); ++i) out.recent_success.push_back(recent[i].item<double>());
  } catch (const c10::Error&) {
  }
  try {
    read_body(archive);
  } catch (const c10::Error& e) {
    throw std::runtime_error(
        fmt::format("checkpoint '{}' does not match this run's config: {}", path, e.what_without_backtrace()));
  } catch (const std::exception& e) {
    throw std::runtime_error(fmt::format("checkpoint '{}': {}", path, e.what()));
  }
  return out;
}

RunMetrics::RunMetrics(const std::string& run_dir)
    : path_((fs::path(run_dir) / "metrics.csv").string()),
      out_(open_for_append(path_)),
      events_(tensorboard_dir(run_dir)) {}

void RunMetrics::write(int64_t env_steps, const std::string& metric, double value) {
  out_ << fmt::format("{},{},{}\n", env_steps, metric, value);
  events_.add_scalar(env_steps, metric, value);
}

void RunMetrics::flush() {
  out_.flush();
  if (!out_)
    throw std::runtime_error(fmt::format("cannot write '{}' (disk full?); the run stops here, resume it from its "
                                         "last checkpoint with --resume",
                                         path_));
  events_.flush();
}

void RunMetrics::episode_ended(bool success) {
  recent_.push_back(success ? 1.0 : 0.0);
  if (recent_.size() > 20) recent_.pop_front();
}

void RunMetrics::set_recent_success(const std::vector<double>& outcomes) { recent_.assign(outcomes.begin(), outcomes.end()); }

void RunMetrics::write_training(int64_t env_steps, int64_t episodes, int64_t updates, const Metrics& last_update,
                                const ProgressLine& progress) {
  write(env_steps, "episodes", static_cast<double>(episodes));
  write(env_steps, "updates", static_cast<double>(updates));
  double recent = 0;
  for (double s : recent_) recent += s;
  write(env_steps, "train_success_recent", recent_.empty() ? 0.0 : recent / recent_.size());
  for (const auto& [name, value] : last_update) write(env_steps, name, value);
  write(env_steps, "wall_seconds", progress.seconds());
  write(env_steps, "updates_per_second", progress.updates_per_second(updates));
  write(env_steps, "env_steps_per_second", progress.steps_per_second(env_steps));
  flush();
}

void RunMetrics::write_eval(int64_t env_steps, const EvalResult& result) {
  write(env_steps, "eval_success_rate", result.success_rate);
  write(env_steps, "eval_wilson_low", result.wilson_low);
  write(env_steps, "eval_wilson_high", result.wilson_high);
  write(env_steps, "eval_mean_length", result.mean_length);
  flush();
}

void RunMetrics::write_eval_frames(int64_t env_steps, const std::vector<envs::Image>& frames) {
  if (frames.empty()) return;
  events_.add_image(env_steps, "eval_frames", tensorboard::frame_grid(tensorboard::evenly_spaced_frames(frames, 8), 4));
  flush();
}

ProgressLine::ProgressLine(bool enabled, int64_t total_steps, int64_t steps_at_start, int64_t updates_at_start)
    : enabled_(enabled),
      total_(total_steps),
      steps_at_start_(steps_at_start),
      updates_at_start_(updates_at_start),
      started_(std::chrono::steady_clock::now()),
      last_print_(started_ - std::chrono::seconds(10)) {}

double ProgressLine::seconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
}

double ProgressLine::steps_per_second(int64_t env_steps) const {
  return (env_steps - steps_at_start_) / std::max(seconds(), 1e-9);
}

double ProgressLine::updates_per_second(int64_t updates) const {
  return (updates - updates_at_start_) / std::max(seconds(), 1e-9);
}

double ProgressLine::recent_steps_per_second(int64_t env_steps) const {
  if (recent_.size() < 2) return steps_per_second(env_steps);
  return (env_steps - recent_.front().second) / std::max(seconds() - recent_.front().first, 1e-9);
}

void ProgressLine::update(int64_t env_steps, int64_t updates, double last_eval_success, int64_t episodes) {
  if (!enabled_) return;
  const double now = seconds();
  if (recent_.empty() || now - recent_.back().first >= 1) recent_.emplace_back(now, env_steps);
  while (recent_.size() > 2 && now - recent_.front().first > 60) recent_.pop_front();
  if (std::chrono::steady_clock::now() - last_print_ < std::chrono::milliseconds(500)) return;
  last_print_ = std::chrono::steady_clock::now();
  const double fraction = std::min(1.0, static_cast<double>(env_steps) / total_);
  const int filled = static_cast<int>(fraction * 24);
  const std::string last = last_eval_success >= 0 ? fmt::format("{:.2f}", last_eval_success) : "-";
  printer_.print(fmt::format("[{}{}] {}/{} steps | {:.1f} upd/s | ETA {} | last eval success {} | episodes {}",
                             std::string(filled, '#'), std::string(24 - filled, '.'), env_steps, total_,
                             updates_per_second(updates),
                             format_duration((total_ - env_steps) / std::max(recent_steps_per_second(env_steps), 1e-9)),
                             last, episodes));
}

void ProgressLine::finish() {
  if (enabled_) printer_.finish();
}

}  // namespace qwm
