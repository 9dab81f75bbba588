#include "qwm/trainer.h"

#include <fmt/format.h>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <utility>

#include "envs/experts/expert.h"
#include "envs/pixel_tasks.h"
#include "qwm/actor_learner.h"
#include "qwm/background_worker.h"
#include "qwm/collector.h"
#include "qwm/distributed.h"
#include "qwm/qwm_policy.h"
#include "qwm/runtime.h"

namespace fs = std::filesystem;

namespace qwm {

std::unique_ptr<envs::Env> make_task_env(const std::string& task, int horizon, bool dense_reward) {
  envs::EnvOptions options;
  options.horizon = horizon;
  options.dense_reward = dense_reward;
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

// Sets LibTorch's thread count for a scope.
class ThreadCountScope {
 public:
  explicit ThreadCountScope(int threads) : saved_(torch::get_num_threads()) { torch::set_num_threads(threads); }
  ~ThreadCountScope() { torch::set_num_threads(saved_); }

 private:
  int saved_;
};

// The multiples of `every` in (before, after]: a step of several env steps can cross one.
bool crossed_multiple(int64_t before, int64_t after, int64_t every) { return every > 0 && before / every != after / every; }

// The config keys that size the agent's networks, for an allocation that fails.
constexpr const char* kNetworkSizes = "the network sizes (critic.hidden_sizes, critic.ensemble_size, actor.*, flow.*, edit.*)";

}  // namespace

TrainSummary train(const RunConfig& config_in, const TrainOptions& options) {
  RunConfig config = config_in;
  const auto& tc = config.train;
  const fs::path run_dir = fs::path(config.runs_dir) / config.run_name();
  EnvFactory make_env = options.make_env;
  if (!make_env) make_env = task_env_factory(config);
  ProcessGroup* group = options.group != nullptr && options.group->world_size() > 1 ? options.group : nullptr;
  if (group != nullptr && tc.overlap)
    throw std::invalid_argument("train.overlap is for one process: with several, the actors act while rank 0 learns");
  if (group != nullptr && group->rank() > 0) {
    TrainSummary summary;
    summary.run_dir = run_dir.string();
    summary.env_steps = run_actor(config, options, *group);
    return summary;
  }

  int64_t env_steps = 0, updates = 0, episodes = 0;
  // Collector's seeds: the e-th episode of the run resets with seed * 1000003 + e. With actors,
  // the envs are theirs (qwm/actor_learner.h) and this process steps none.
  const uint64_t seed_base = static_cast<uint64_t>(config.seed) * 1'000'003ULL;
  Collector collector(make_env, group != nullptr ? 1 : static_cast<int>(tc.num_envs), config.replay.obs_keys, seed_base,
                      episodes);
  const int64_t state_dim = collector.state_dim(), action_dim = collector.action_dim();
  std::unique_ptr<ActorLink> actors;
  std::vector<int64_t> actor_episodes;  // per rank, the episodes it has played
  if (group != nullptr) {
    actors = std::make_unique<ActorLink>(*group, static_cast<int>(tc.num_envs), state_dim, action_dim);
    actor_episodes.assign(static_cast<size_t>(group->world_size()), 0);
  }

  auto agent = naming_out_of_memory(kNetworkSizes, [&] { return make_agent(config, state_dim, action_dim); });
  // train.overlap: an acting copy of the agent, refreshed from the learning one after every step.
  // Each side runs on one LibTorch thread: a learner on two OpenMP threads beside the acting thread
  // oversubscribes the two cores (docs/performance.md, "Training loop").
  std::unique_ptr<Agent> acting_agent;
  std::unique_ptr<BackgroundWorker> learner;
  std::optional<ThreadCountScope> acting_threads;
  if (tc.overlap) {
    acting_agent = naming_out_of_memory(kNetworkSizes, [&] { return make_agent(config, state_dim, action_dim); });
    acting_agent->generator().set_current_seed(static_cast<uint64_t>(config.seed) * 7919 + 1'000'003);
    learner = std::make_unique<BackgroundWorker>(1);
    acting_threads.emplace(1);
  }
  Agent& actor = acting_agent ? *acting_agent : *agent;
  auto policy = make_policy(config, actor, state_dim, action_dim, make_env);
  ReplayBuffer replay = naming_out_of_memory("replay.capacity", [&] {
    return ReplayBuffer(config.replay.capacity, state_dim, action_dim, config.replay.offline_ratio, agent->device());
  });
  if (options.demos) {
    replay.set_offline(*options.demos, options.demo_lengths);
  } else if (!config.replay.offline_data.empty()) {
    auto demos = load_robomimic_demos(config.replay.offline_data, config.replay.filter_key, config.replay.obs_keys);
    if (config.train.dense_reward) relabel_dense_rewards(demos, config.replay.offline_data, config.task);
    if (demos.state_dim() != state_dim || demos.action_dim() != action_dim)
      throw std::runtime_error(fmt::format(
          "demos '{}' have state/action dims {}/{} but task {} has {}/{}: check replay.obs_keys and the task",
          config.replay.offline_data, demos.state_dim(), demos.action_dim(), config.task, state_dim, action_dim));
    replay.set_offline(demos.transitions, demos.episode_lengths);
  }

  int64_t next_checkpoint = tc.checkpoint_every > 0 ? tc.checkpoint_every : -1;
  std::vector<double> resumed_success;  // the recent-success window of a resumed run
  std::unique_ptr<RunMetrics> metrics;   // opened once the run folder exists
  auto save_checkpoint = [&] {
    save_run_checkpoint(run_dir.string(), RunKind::State, {env_steps, updates, episodes, metrics->recent_success()},
                        config, [&](torch::serialize::OutputArchive& archive) {
                          agent->save(archive);
                          replay.save(archive);
                          if (acting_agent) archive.write("trainer/acting_generator", acting_agent->generator().get_state());
                          if (actors) archive.write("trainer/actor_episodes", torch::tensor(actor_episodes, torch::kLong));
                        });
  };

  std::optional<UnstartedRunCleanup> cleanup;  // a new run that fails to start leaves nothing
  if (options.resume) {
    const auto counters = load_run_checkpoint(run_dir.string(), RunKind::State, [&](torch::serialize::InputArchive& archive) {
      agent->load(archive);
      replay.load(archive);
      torch::Tensor acting_generator;
      // A run resumed with train.overlap switched on keeps the fresh acting seed.
      if (acting_agent && archive.try_read("trainer/acting_generator", acting_generator))
        acting_agent->generator().set_state(acting_generator);
      torch::Tensor played;
      const bool had_actors = archive.try_read("trainer/actor_episodes", played);
      const int64_t processes = had_actors ? played.numel() : 1;
      if (processes != static_cast<int64_t>(std::max<size_t>(actor_episodes.size(), 1)))
        throw std::runtime_error(fmt::format("run '{}' was trained as {} process(es): resume it with WORLD_SIZE={}",
                                             run_dir.string(), processes, processes));
      if (had_actors) actor_episodes.assign(played.data_ptr<int64_t>(), played.data_ptr<int64_t>() + played.numel());
    });
    env_steps = counters.env_steps;
    updates = counters.updates;
    episodes = counters.episodes;
    resumed_success = counters.recent_success;
    next_checkpoint = tc.checkpoint_every > 0 ? (env_steps / tc.checkpoint_every + 1) * tc.checkpoint_every : -1;
    // Rows written after the checkpoint (a run that went on past it) are dropped: they will be
    // written again by the resumed run.
    truncate_metrics_after(run_dir.string(), env_steps);
    collector.restart_seeds_at(episodes);
  } else {
    start_run_folder(run_dir.string(), config);
    cleanup.emplace(run_dir.string());
  }
  if (acting_agent) copy_networks(*agent, *acting_agent);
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
  // One Agent::update (utd critic updates, one actor update) per env step from train.start_steps on.
  auto learn = [&](int64_t env_step_count) {
    if (replay.online().size() + replay.offline().size() == 0) return;
    for (int64_t i = 0; i < env_step_count; ++i) {
      last_update = naming_out_of_memory("train.batch (x train.utd) or the network sizes", [&] {
        return agent->update(agent->sample_updates(replay, tc.batch, tc.utd), tc.utd);
      });
      updates += tc.utd;
    }
  };
  // train.overlap: the learning owed for the last step's env steps, done while the next step acts.
  int64_t owed_learning = 0;
  auto catch_up = [&] {
    learn(std::exchange(owed_learning, 0));
    if (acting_agent) copy_networks(*agent, *acting_agent);
  };

  // Checkpoints and the end of the run wait for every env's episode to end, so a checkpoint
  // never cuts an episode and a resumed run starts where the uninterrupted one stood.
  // A stop request (qwm/runtime.h) drains like the end of the run; with actors it is not read.
  auto stopping = [&] { return !actors && stop_requested(); };
  auto draining = [&] {
    return stopping() || env_steps >= tc.env_steps || (next_checkpoint > 0 && env_steps >= next_checkpoint);
  };
  auto checkpoint_between_episodes = [&] {
    save_checkpoint();
    next_checkpoint = (env_steps / tc.checkpoint_every + 1) * tc.checkpoint_every;
  };
  bool restart_actors = true;  // the actors' first orders, and those after a checkpoint
  int64_t rounds = 0;          // since the actors last restarted
  auto order_actors = [&](bool stop) {
    const bool restart = std::exchange(restart_actors, false);
    if (restart) rounds = 0;
    const bool weights = rounds++ % tc.actor_sync_every == 0;
    actors->send_orders({draining(), stop, restart, weights, env_steps, actor_episodes}, *agent);
  };
  if (actors) order_actors(false);

  for (;;) {
    std::vector<CollectedStep> steps;
    ActorLink::Round round;
    if (actors) {
      round = actors->receive_round();
      if (round.all_idle) {  // they drained
        const bool over = env_steps >= tc.env_steps;
        if (!over) checkpoint_between_episodes();
        restart_actors = true;
        order_actors(over);
        if (over) break;
        continue;
      }
      steps = std::move(round.steps);
    } else {
      if (!draining()) collector.start_idle_envs();
      if (collector.live_envs() == 0) {
        catch_up();
        if (env_steps >= tc.env_steps || stopping()) break;
        checkpoint_between_episodes();
        continue;
      }
      const auto states = collector.live_states();
      if (learner) learner->start([&, owed = std::exchange(owed_learning, 0)] { learn(owed); });
      try {
        steps = collector.step(policy->act(states, ActMode::Sample, collector.live_episodes(),
                                           policy->needs_simulator_states() ? collector.live_simulator_states()
                                                                            : torch::Tensor()));
      } catch (...) {
        if (learner) learner->wait();
        throw;
      }
      if (learner) {
        learner->wait();
        copy_networks(*agent, *acting_agent);
      }
    }

    const int64_t steps_before = env_steps;
    for (size_t i = 0; i < steps.size(); ++i) {
      const auto& step = steps[i];
      ++env_steps;
      // One stream per env of every process, so that the replay links each episode's steps.
      const int stream = (actors ? round.ranks[i] : 0) * static_cast<int>(tc.num_envs) + step.env;
      if (step.unstable) replay.end_episode(stream);
      if (!step.unstable) {
        replay.add(row_tensor(step.state), row_tensor(step.action), step.reward, row_tensor(step.next_state),
                   step.terminated, {stream, step.episode_over()});
        if (options.on_env_step)
          options.on_env_step({step.state, step.action, step.next_state, step.reward, step.terminated, step.truncated});
      }
      if (step.episode_over()) {
        ++episodes;
        if (actors) ++actor_episodes[static_cast<size_t>(round.ranks[i])];
        metrics->episode_ended(step.success);
      }
    }
    if (actors) order_actors(false);  // they act on these weights while this process learns
    const int64_t learning_steps = std::max<int64_t>(0, env_steps - std::max(steps_before, tc.start_steps - 1));
    if (learner) owed_learning += learning_steps;
    else learn(learning_steps);
    if (crossed_multiple(steps_before, env_steps, tc.log_every))
      metrics->write_training(env_steps, episodes, updates, last_update, progress);
    if (crossed_multiple(steps_before, env_steps, tc.eval_every)) run_eval();
    progress.update(env_steps, updates, summary.last_eval ? summary.last_eval->success_rate : -1, episodes);
  }
  progress.finish();
  summary.stopped = env_steps < tc.env_steps;
  if (tc.eval_every == 0 && !summary.stopped) run_eval();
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
  if (envs::is_pixel_task(run.config.task))
    throw std::invalid_argument(fmt::format("run '{}' is a pixel run (task {}): only state runs load here (a pixel run is "
                                            "evaluated by qwm train itself, train.eval_every; qwm export writes its policy)",
                                            run_dir, run.config.task));
  auto env = make_task_env(run.config.task, static_cast<int>(run.config.train.horizon), run.config.train.dense_reward);
  run.state_dim = static_cast<int64_t>(observation_vector(env->reset(0), run.config.replay.obs_keys).size());
  run.action_dim = env->action_dim();
  run.agent = make_agent(run.config, run.state_dim, run.action_dim);
  load_run_checkpoint(run_dir, RunKind::State, [&](torch::serialize::InputArchive& archive) { run.agent->load(archive); });
  return run;
}

}  // namespace qwm
