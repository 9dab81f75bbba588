#include "qwm/evaluator.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "envs/experts/expert.h"  // wilson_interval
#include "envs/render/video_writer.h"
#include "qwm/qwm_policy.h"
#include "qwm/trainer.h"
#include "qwm/world_model_bounds.h"

namespace fs = std::filesystem;

namespace qwm {

namespace {

// An ObservationActor that also sees the live envs (in the order of their observations).
using EnvActor = std::function<torch::Tensor(const std::vector<const envs::Observation*>& obs,
                                             const std::vector<int>& episodes, const std::vector<const envs::Env*>& envs)>;

// One frame of an evaluation video: each of the cameras at video_size, side by side.
envs::Image video_frame(envs::Env& env, const EvalOptions& options) {
  std::vector<envs::Image> views;
  for (const auto& camera : options.video_cameras) views.push_back(env.render(camera, options.video_size, options.video_size));
  return envs::side_by_side(views);
}

EvalResult run_on_envs(const EnvFactory& make_env, const EvalOptions& options, const EnvActor& act,
                       const std::function<void(const ObservedStep&)>& observe) {
  if (options.episodes < 1) throw std::invalid_argument("evaluation needs at least 1 episode");
  const int parallel = std::max(1, std::min(options.parallel, options.episodes));
  std::vector<std::unique_ptr<envs::Env>> envs;
  for (int i = 0; i < parallel; ++i) envs.push_back(make_env());
  if (!options.video_dir.empty()) fs::create_directories(options.video_dir);
  EvalResult result;
  result.episode_success.assign(options.episodes, 0);
  int64_t total_length = 0;
  for (int wave = 0; wave < options.episodes; wave += parallel) {
    const int count = std::min(parallel, options.episodes - wave);
    std::vector<envs::Observation> obs(count);
    std::vector<bool> live(count, true);
    std::vector<std::unique_ptr<envs::VideoWriter>> videos(count);
    for (int j = 0; j < count; ++j) {
      obs[j] = envs[j]->reset(options.seed + static_cast<uint64_t>(wave + j));
      if (!options.video_dir.empty()) {
        const auto first = video_frame(*envs[j], options);
        videos[j] = std::make_unique<envs::VideoWriter>(fmt::format("{}/episode_{:03}.mp4", options.video_dir, wave + j),
                                                        first.width, first.height);
        videos[j]->write(first);
      }
    }
    for (;;) {
      std::vector<int> active, episode_ids;
      std::vector<const envs::Observation*> live_obs;
      std::vector<const envs::Env*> live_envs;
      for (int j = 0; j < count; ++j)
        if (live[j]) {
          active.push_back(j);
          episode_ids.push_back(wave + j);
          live_obs.push_back(&obs[j]);
          live_envs.push_back(envs[j].get());
        }
      if (active.empty()) break;
      const auto actions = act(live_obs, episode_ids, live_envs).to(torch::kCPU, torch::kFloat64).contiguous();
      for (size_t i = 0; i < active.size(); ++i) {
        const int j = active[i];
        const auto row = actions[static_cast<int64_t>(i)];
        std::vector<double> action(row.data_ptr<double>(), row.data_ptr<double>() + row.numel());
        const int step_index = envs[j]->steps_taken();
        auto step = envs[j]->step(action);
        // An episode is scored at its first success, as Robomimic's rollouts are: under a dense
        // reward the env itself would run on to its horizon.
        const bool done = step.terminated || step.truncated || step.unstable || step.success;
        if (observe) observe({wave + j, step_index, obs[j], action, step, done});
        obs[j] = step.obs;
        if (videos[j]) videos[j]->write(video_frame(*envs[j], options));
        if (done) {
          live[j] = false;
          result.successes += step.success ? 1 : 0;
          result.episode_success[wave + j] = step.success ? 1 : 0;
          total_length += envs[j]->steps_taken();
          if (videos[j]) videos[j]->close();
        }
      }
    }
  }
  result.episodes = options.episodes;
  result.success_rate = static_cast<double>(result.successes) / result.episodes;
  std::tie(result.wilson_low, result.wilson_high) = envs::wilson_interval(result.successes, result.episodes);
  result.mean_length = static_cast<double>(total_length) / result.episodes;
  return result;
}

// The state-vector loop under run_episodes and run_episodes_with_simulator_states.
EvalResult run_state_episodes(const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                              const EvalOptions& options, const SimulatorBatchActor& act, bool simulator_states,
                              const std::function<void(const EpisodeStep&)>& observe) {
  const auto state_actor = [&](const std::vector<const envs::Observation*>& obs, const std::vector<int>& episodes,
                               const std::vector<const envs::Env*>& envs) {
    std::vector<std::vector<float>> states;
    for (const auto* o : obs) states.push_back(observation_vector(*o, obs_keys));
    return act(stack_rows(states), simulator_states ? qwm::simulator_states(envs) : torch::Tensor(), episodes);
  };
  std::function<void(const ObservedStep&)> state_observer;
  if (observe) {
    state_observer = [&](const ObservedStep& s) {
      observe({s.episode, s.step, observation_vector(s.obs, obs_keys), s.action, s.result, s.done});
    };
  }
  return run_on_envs(make_env, options, state_actor, state_observer);
}

// Whether a variant's own overrides set search.at to none (the last one naming it wins, as in
// the config), read with the config's own parser so that any spelling it accepts counts.
bool turns_search_off(const std::vector<std::string>& overrides) {
  bool off = false;
  for (const auto& o : overrides) {
    const auto eq = o.find('=');
    if (eq != std::string::npos && o.substr(0, eq) == "search.at") off = parse_search_at(o.substr(eq + 1)) == SearchAt::None;
  }
  return off;
}

}  // namespace

EvalResult run_observed_episodes(const EnvFactory& make_env, const EvalOptions& options,
                                 const ObservationActor& act,
                                 const std::function<void(const ObservedStep&)>& observe) {
  return run_on_envs(
      make_env, options,
      [&](const std::vector<const envs::Observation*>& obs, const std::vector<int>& episodes,
          const std::vector<const envs::Env*>&) { return act(obs, episodes); },
      observe);
}

EvalResult run_episodes(const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                        const EvalOptions& options, const BatchActor& act,
                        const std::function<void(const EpisodeStep&)>& observe) {
  return run_state_episodes(
      make_env, obs_keys, options,
      [&](const torch::Tensor& states, const torch::Tensor&, const std::vector<int>& episodes) {
        return act(states, episodes);
      },
      /*simulator_states=*/false, observe);
}

EvalResult run_episodes_with_simulator_states(const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                                              const EvalOptions& options, const SimulatorBatchActor& act,
                                              const std::function<void(const EpisodeStep&)>& observe) {
  return run_state_episodes(make_env, obs_keys, options, act, /*simulator_states=*/true, observe);
}

EvalResult evaluate(QwmPolicy& policy, const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                    const EvalOptions& options) {
  auto& generator = policy.agent().generator();
  const auto saved_state = generator.get_state();
  generator.set_current_seed(options.seed);
  // An evaluation's plans are its own: none carried in from training, none left behind.
  policy.reset_planner();
  EvalResult result;
  try {
    const SimulatorBatchActor act = [&](const torch::Tensor& states, const torch::Tensor& simulator_states,
                                        const std::vector<int>& episodes) {
      return policy.act(states, ActMode::Eval, {episodes.begin(), episodes.end()}, simulator_states);
    };
    result = run_state_episodes(make_env, obs_keys, options, act, policy.needs_simulator_states(), {});
  } catch (...) {
    generator.set_state(saved_state);
    policy.reset_planner();
    throw;
  }
  generator.set_state(saved_state);
  policy.reset_planner();
  return result;
}

torch::Tensor stack_rows(const std::vector<std::vector<float>>& rows) {
  const int64_t dim = static_cast<int64_t>(rows.at(0).size());
  auto out = torch::empty({static_cast<int64_t>(rows.size()), dim}, torch::kFloat32);
  for (size_t i = 0; i < rows.size(); ++i) std::copy(rows[i].begin(), rows[i].end(), out.data_ptr<float>() + i * dim);
  return out;
}

void apply_search_switch(RunConfig& config, const std::string& search) {
  if (search == "on") {
    config.search.at = SearchAt::Eval;
  } else if (search == "off") {
    config.search.at = SearchAt::None;
  } else if (!search.empty()) {
    throw std::invalid_argument(fmt::format("--search {}: use on or off", search));
  }
}

EnvFactory task_env_factory(const RunConfig& config) {
  return [task = config.task, horizon = static_cast<int>(config.train.horizon), dense = config.train.dense_reward] {
    return make_task_env(task, horizon, dense);
  };
}

EvalResult evaluate_run(const std::string& run_dir, const EvalRunOptions& options) {
  auto run = load_run_agent(run_dir, options.overrides, options.checkpoint);
  RunConfig& config = run.config;
  apply_search_switch(config, options.search);
  auto policy = make_policy(config, *run.agent, run.state_dim, run.action_dim);
  return evaluate(*policy, task_env_factory(config), config.replay.obs_keys, options.eval);
}

PairedDifference paired_difference(const std::vector<int>& first, const std::vector<int>& second, double z) {
  if (first.size() != second.size() || first.empty())
    throw std::invalid_argument(fmt::format("paired_difference needs two non-empty outcome lists of one size (got {} and {})",
                                            first.size(), second.size()));
  PairedDifference out;
  for (size_t i = 0; i < first.size(); ++i) {
    const bool x = first[i] != 0, y = second[i] != 0;
    (x && y ? out.both : x ? out.first_only : y ? out.second_only : out.neither) += 1;
  }
  const int n = static_cast<int>(first.size());
  const double a = out.both, b = out.first_only, c = out.second_only, d = out.neither;
  out.difference = (b - c) / n;
  const double p1 = (a + b) / n, p2 = (a + c) / n;
  const auto [l1, u1] = envs::wilson_interval(out.both + out.first_only, n, z);
  const auto [l2, u2] = envs::wilson_interval(out.both + out.second_only, n, z);
  // Newcombe (1998), method 10: the two Wilson intervals combined with the correlation phi of the
  // paired outcomes (phi = 0 when a margin of the table is empty).
  const double denominator = (a + b) * (c + d) * (a + c) * (b + d);
  const double phi = denominator > 0 ? (a * d - b * c) / std::sqrt(denominator) : 0.0;
  const double delta = std::sqrt(std::max(0.0, (p1 - l1) * (p1 - l1) - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) * (u2 - p2)));
  const double epsilon = std::sqrt(std::max(0.0, (u1 - p1) * (u1 - p1) - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) * (p2 - l2)));
  out.low = std::max(-1.0, out.difference - delta);
  out.high = std::min(1.0, out.difference + epsilon);
  return out;
}

SearchComparison compare_search(const std::string& run_dir, const EvalRunOptions& options,
                                const std::vector<std::vector<std::string>>& variants) {
  if (variants.empty()) throw std::invalid_argument("compare_search: no search variant given");
  SearchComparison comparison;
  EvalRunOptions arm = options;
  arm.search = "off";
  comparison.off = evaluate_run(run_dir, arm);
  for (const auto& overrides : variants) {
    SearchComparison::Variant variant;
    variant.overrides = overrides;
    arm.overrides = options.overrides;
    arm.overrides.insert(arm.overrides.end(), overrides.begin(), overrides.end());
    const auto searched = load_run_config_for_resume(run_dir, arm.overrides);
    variant.searched = !turns_search_off(overrides);
    arm.search = variant.searched ? "on" : "off";
    variant.world_model = to_string(searched.world_model.kind);
    variant.planner = search::to_string(searched.search.planner);
    variant.depth = searched.search.params.depth;
    variant.on = evaluate_run(run_dir, arm);
    variant.difference = paired_difference(variant.on.episode_success, comparison.off.episode_success);
    comparison.variants.push_back(std::move(variant));
  }
  return comparison;
}

}  // namespace qwm
