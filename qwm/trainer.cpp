#include "qwm/trainer.h"

#include <fmt/format.h>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "envs/experts/expert.h"
#include "qwm/qwm_policy.h"
#include "qwm/reach_env.h"

namespace fs = std::filesystem;

namespace qwm {

std::unique_ptr<envs::Env> make_task_env(const std::string& task, int horizon) {
  if (task == "reach1d") return std::make_unique<ReachEnv>(horizon > 0 ? horizon : 30);
  envs::EnvOptions options;
  options.horizon = horizon;
  return envs::make_env(task, options);
}

std::vector<float> observation_vector(const envs::Observation& obs, const std::vector<std::string>& keys) {
  std::vector<float> out;
  if (obs.low_dim.size() == 1 && obs.low_dim[0].first == "state") {
    for (double v : obs.low_dim[0].second) out.push_back(static_cast<float>(v));
    return out;
  }
  if (keys.empty()) throw std::invalid_argument("replay.obs_keys is empty: name the observation keys");
  for (const auto& key : keys)
    for (double v : obs.at(key)) out.push_back(static_cast<float>(v));
  return out;
}

namespace {

torch::Tensor row_tensor(const std::vector<float>& values) {
  return torch::tensor(values, torch::kFloat32).unsqueeze(0);
}

std::vector<double> to_doubles(const torch::Tensor& t) {
  const auto c = t.detach().to(torch::kCPU, torch::kFloat64).contiguous();
  return std::vector<double>(c.data_ptr<double>(), c.data_ptr<double>() + c.numel());
}

std::vector<float> to_floats(const std::vector<double>& v) { return std::vector<float>(v.begin(), v.end()); }

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  const auto s = static_cast<int64_t>(seconds);
  if (s >= 3600) return fmt::format("{}h{:02}m", s / 3600, (s % 3600) / 60);
  if (s >= 60) return fmt::format("{}m{:02}s", s / 60, s % 60);
  return fmt::format("{}s", s);
}

constexpr int64_t kCheckpointMagic = 0x51574D52554E31;  // "QWMRUN1"

torch::Tensor text_tensor(const std::string& text) {
  return torch::from_blob(const_cast<char*>(text.data()), {static_cast<int64_t>(text.size())}, torch::kUInt8).clone();
}

}  // namespace

void start_run_folder(const std::string& run_dir, RunConfig config) {
  const fs::path dir(run_dir);
  if (fs::exists(dir / "checkpoints" / "latest.pt"))
    throw std::runtime_error(fmt::format("run folder '{}' already holds a run: pass --resume {} to continue it, "
                                         "or choose another name=",
                                         run_dir, run_dir));
  fs::create_directories(dir);
  std::ofstream(dir / "config.yaml") << dump_run_config(config, true);
  std::ofstream(dir / "metrics.csv", std::ios::trunc) << "env_steps,metric,value\n";
}

void truncate_metrics_after(const std::string& run_dir, int64_t env_steps) {
  std::vector<MetricRow> kept;
  for (const auto& row : read_metrics(run_dir))
    if (row.env_steps <= env_steps) kept.push_back(row);
  std::ofstream out(fs::path(run_dir) / "metrics.csv", std::ios::trunc);
  out << "env_steps,metric,value\n";
  for (const auto& row : kept) out << fmt::format("{},{},{}\n", row.env_steps, row.metric, row.value);
}

RunMetrics::RunMetrics(const std::string& run_dir) : out_(fs::path(run_dir) / "metrics.csv", std::ios::app) {
  if (!out_) throw std::runtime_error(fmt::format("cannot append to '{}/metrics.csv'", run_dir));
}

void RunMetrics::write(int64_t env_steps, const std::string& metric, double value) {
  out_ << fmt::format("{},{},{}\n", env_steps, metric, value);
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
  out_.flush();
}

void RunMetrics::write_eval(int64_t env_steps, const EvalResult& result) {
  write(env_steps, "eval_success_rate", result.success_rate);
  write(env_steps, "eval_wilson_low", result.wilson_low);
  write(env_steps, "eval_wilson_high", result.wilson_high);
  write(env_steps, "eval_mean_length", result.mean_length);
  out_.flush();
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

void ProgressLine::update(int64_t env_steps, int64_t updates, double last_eval_success, int64_t episodes) {
  if (!enabled_ || std::chrono::steady_clock::now() - last_print_ < std::chrono::milliseconds(500)) return;
  last_print_ = std::chrono::steady_clock::now();
  const double fraction = std::min(1.0, static_cast<double>(env_steps) / total_);
  const int filled = static_cast<int>(fraction * 24);
  const std::string last = last_eval_success >= 0 ? fmt::format("{:.2f}", last_eval_success) : "-";
  fmt::print(stderr, "\r[{}{}] {}/{} steps | {:.1f} upd/s | ETA {} | last eval success {} | episodes {}   ",
             std::string(filled, '#'), std::string(24 - filled, '.'), env_steps, total_, updates_per_second(updates),
             format_duration((total_ - env_steps) / std::max(steps_per_second(env_steps), 1e-9)), last, episodes);
}

void ProgressLine::finish() {
  if (enabled_) fmt::print(stderr, "\n");
}

RunConfig load_run_config_for_resume(const std::string& run_dir, const std::vector<std::string>& overrides) {
  const fs::path dir(run_dir);
  const auto config_path = dir / "config.yaml";
  if (!fs::exists(config_path))
    throw std::runtime_error(fmt::format("'{}' is not a run folder: it has no config.yaml", run_dir));
  if (!fs::exists(dir / "checkpoints" / "latest.pt"))
    throw std::runtime_error(fmt::format("run '{}' has no checkpoints/latest.pt to resume from", run_dir));
  std::vector<std::string> all = overrides;
  auto absolute = fs::absolute(dir).lexically_normal();
  if (absolute.filename().empty()) absolute = absolute.parent_path();
  all.push_back("name=" + absolute.filename().string());
  all.push_back("runs_dir=" + absolute.parent_path().string());
  return load_run_config({config_path.string()}, all);
}

TrainSummary train(const RunConfig& config_in, const TrainOptions& options) {
  RunConfig config = config_in;
  const auto& tc = config.train;
  const fs::path run_dir = fs::path(config.runs_dir) / config.run_name();
  const fs::path checkpoint_path = run_dir / "checkpoints" / "latest.pt";
  EnvFactory make_env = options.make_env;
  if (!make_env) make_env = task_env_factory(config);
  auto env = make_env();

  // Dimensions from the env itself.
  const auto first_obs = env->reset(0);
  const int64_t state_dim = static_cast<int64_t>(observation_vector(first_obs, config.replay.obs_keys).size());
  const int64_t action_dim = env->action_dim();

  auto agent = make_agent(config, state_dim, action_dim);
  auto policy = make_policy(config, *agent, state_dim, action_dim);
  ReplayBuffer replay(config.replay.capacity, state_dim, action_dim, config.replay.offline_ratio);
  if (options.demos) {
    replay.set_offline(*options.demos);
  } else if (!config.replay.offline_data.empty()) {
    const auto demos = load_robomimic_demos(config.replay.offline_data, config.replay.filter_key, config.replay.obs_keys);
    if (demos.state_dim() != state_dim || demos.action_dim() != action_dim)
      throw std::runtime_error(fmt::format(
          "demos '{}' have state/action dims {}/{} but task {} has {}/{}: check replay.obs_keys and the task",
          config.replay.offline_data, demos.state_dim(), demos.action_dim(), config.task, state_dim, action_dim));
    replay.set_offline(demos.transitions);
  }

  int64_t env_steps = 0, updates = 0, episodes = 0;
  int64_t next_checkpoint = tc.checkpoint_every > 0 ? tc.checkpoint_every : -1;
  std::vector<double> resumed_success;  // the recent-success window of a resumed run
  std::unique_ptr<RunMetrics> metrics;   // opened once the run folder exists
  auto save_checkpoint = [&] {
    torch::serialize::OutputArchive archive;
    archive.write("meta/magic", torch::tensor(kCheckpointMagic));
    archive.write("meta/counters", torch::tensor({env_steps, updates, episodes, next_checkpoint}, torch::kLong));
    archive.write("meta/recent_success", torch::tensor(metrics->recent_success(), torch::kFloat64));
    archive.write("meta/config", text_tensor(dump_run_config(config)));
    agent->save(archive);
    replay.save(archive);
    fs::create_directories(checkpoint_path.parent_path());
    const auto temp = checkpoint_path.string() + ".tmp";
    archive.save_to(temp);
    fs::rename(temp, checkpoint_path);
  };

  if (options.resume) {
    if (!fs::exists(checkpoint_path))
      throw std::runtime_error(fmt::format("cannot resume: '{}' does not exist", checkpoint_path.string()));
    torch::serialize::InputArchive archive;
    try {
      archive.load_from(checkpoint_path.string());
    } catch (const c10::Error&) {
      throw std::runtime_error(fmt::format("checkpoint '{}' is corrupt or not a qwm run checkpoint (delete it and "
                                           "start a new run, or restore a backup)",
                                           checkpoint_path.string()));
    }
    torch::Tensor magic, counters, recent;
    try {
      archive.read("meta/magic", magic);
      archive.read("meta/counters", counters);
      archive.read("meta/recent_success", recent);
    } catch (const c10::Error&) {
      throw std::runtime_error(fmt::format("'{}' is not a qwm run checkpoint", checkpoint_path.string()));
    }
    if (magic.item<int64_t>() != kCheckpointMagic)
      throw std::runtime_error(fmt::format("'{}' is not a qwm run checkpoint", checkpoint_path.string()));
    try {
      agent->load(archive);
      replay.load(archive);
    } catch (const c10::Error& e) {
      throw std::runtime_error(fmt::format("checkpoint '{}' does not match this run's config: {}",
                                           checkpoint_path.string(), e.what_without_backtrace()));
    }
    env_steps = counters[0].item<int64_t>();
    updates = counters[1].item<int64_t>();
    episodes = counters[2].item<int64_t>();
    next_checkpoint = tc.checkpoint_every > 0 ? (env_steps / tc.checkpoint_every + 1) * tc.checkpoint_every : -1;
    for (int64_t i = 0; i < recent.numel(); ++i) resumed_success.push_back(recent[i].item<double>());
    // Rows written after the checkpoint (a run that went on past it) are dropped: they will be
    // written again by the resumed run.
    truncate_metrics_after(run_dir.string(), env_steps);
  } else {
    start_run_folder(run_dir.string(), config);
  }
  metrics = std::make_unique<RunMetrics>(run_dir.string());
  metrics->set_recent_success(resumed_success);

  TrainSummary summary;
  summary.run_dir = run_dir.string();
  EvalOptions eval_options;
  eval_options.episodes = static_cast<int>(tc.eval_episodes);
  eval_options.parallel = static_cast<int>(tc.eval_parallel);
  auto run_eval = [&] {
    const auto result = evaluate(*policy, make_env, config.replay.obs_keys, eval_options);
    metrics->write_eval(env_steps, result);
    summary.last_eval = result;
  };

  ProgressLine progress(tc.progress, tc.env_steps, env_steps, updates);
  Metrics last_update;
  bool running = false;
  envs::Observation obs;
  double episode_return = 0;

  for (;;) {
    if (!running) {
      if (env_steps >= tc.env_steps) break;
      obs = env->reset(static_cast<uint64_t>(config.seed) * 1'000'003ULL + static_cast<uint64_t>(episodes));
      running = true;
      episode_return = 0;
    }
    const auto state = observation_vector(obs, config.replay.obs_keys);
    const auto state_tensor = row_tensor(state);
    const auto action_tensor = policy->act(state_tensor, ActMode::Sample).to(torch::kCPU);
    const auto action = to_doubles(action_tensor);
    auto step = env->step(action);
    ++env_steps;
    episode_return += step.reward;
    if (!step.unstable) {
      const auto next_state = observation_vector(step.obs, config.replay.obs_keys);
      replay.add(state_tensor, action_tensor.to(torch::kFloat32), step.reward, row_tensor(next_state), step.terminated);
      if (options.on_env_step)
        options.on_env_step({state, to_floats(action), next_state, step.reward, step.terminated, step.truncated});
    }
    obs = step.obs;
    if (env_steps >= tc.start_steps && replay.online().size() + replay.offline().size() > 0) {
      last_update = agent->update(replay.sample(tc.batch, tc.utd, agent->generator()), tc.utd);
      updates += tc.utd;
    }
    const bool episode_over = step.terminated || step.truncated || step.unstable;
    if (episode_over) {
      running = false;
      ++episodes;
      metrics->episode_ended(step.success);
    }
    if (env_steps % tc.log_every == 0) metrics->write_training(env_steps, episodes, updates, last_update, progress);
    if (tc.eval_every > 0 && env_steps % tc.eval_every == 0) run_eval();
    if (episode_over && next_checkpoint > 0 && env_steps >= next_checkpoint) {
      save_checkpoint();
      next_checkpoint = (env_steps / tc.checkpoint_every + 1) * tc.checkpoint_every;
    }
    progress.update(env_steps, updates, summary.last_eval ? summary.last_eval->success_rate : -1, episodes);
  }
  progress.finish();
  if (tc.eval_every == 0) run_eval();
  save_checkpoint();
  if (options.on_finish) options.on_finish(replay);
  summary.env_steps = env_steps;
  summary.updates = updates;
  summary.episodes = episodes;
  return summary;
}

LoadedRun load_run_agent(const std::string& run_dir, const std::vector<std::string>& overrides) {
  LoadedRun run;
  run.config = load_run_config_for_resume(run_dir, overrides);
  auto env = make_task_env(run.config.task, static_cast<int>(run.config.train.horizon));
  run.state_dim = static_cast<int64_t>(observation_vector(env->reset(0), run.config.replay.obs_keys).size());
  run.action_dim = env->action_dim();
  run.agent = make_agent(run.config, run.state_dim, run.action_dim);
  const auto checkpoint = (fs::path(run_dir) / "checkpoints" / "latest.pt").string();
  if (!fs::exists(checkpoint))
    throw std::runtime_error(fmt::format("run '{}' has no checkpoint yet ({}): let qwm train write one (train.checkpoint_every)", run_dir, checkpoint));
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(checkpoint);
  } catch (const c10::Error&) {
    throw std::runtime_error(fmt::format("checkpoint '{}' is corrupt or not a qwm run checkpoint", checkpoint));
  }
  run.agent->load(archive);
  return run;
}

}  // namespace qwm
