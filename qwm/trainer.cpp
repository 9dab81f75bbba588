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

namespace fs = std::filesystem;

namespace qwm {

std::unique_ptr<envs::Env> make_task_env(const std::string& task, int horizon) {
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

}  // namespace

TrainSummary train(const RunConfig& config_in, const TrainOptions& options) {
  RunConfig config = config_in;
  const auto& tc = config.train;
  const fs::path run_dir = fs::path(config.runs_dir) / config.run_name();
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
    save_run_checkpoint(run_dir.string(), RunKind::State, {env_steps, updates, episodes, metrics->recent_success()},
                        config, [&](torch::serialize::OutputArchive& archive) {
                          agent->save(archive);
                          replay.save(archive);
                        });
  };

  if (options.resume) {
    const auto counters = load_run_checkpoint(run_dir.string(), RunKind::State, [&](torch::serialize::InputArchive& archive) {
      agent->load(archive);
      replay.load(archive);
    });
    env_steps = counters.env_steps;
    updates = counters.updates;
    episodes = counters.episodes;
    resumed_success = counters.recent_success;
    next_checkpoint = tc.checkpoint_every > 0 ? (env_steps / tc.checkpoint_every + 1) * tc.checkpoint_every : -1;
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
  load_run_checkpoint(run_dir, RunKind::State, [&](torch::serialize::InputArchive& archive) { run.agent->load(archive); });
  return run;
}

}  // namespace qwm
