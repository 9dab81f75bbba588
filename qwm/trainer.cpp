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
#include "qwm/seed_schedule.h"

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

// The config keys that size the agent's networks, for an allocation that fails.
constexpr const char* kNetworkSizes = "the network sizes (critic.hidden_sizes, critic.ensemble_size, actor.*, flow.*, edit.*)";

// The loop of one state run on rank 0 (or of one process): its envs, or with several processes
// its actors (qwm/actor_learner.h), the agent, the replay and the learning schedule; the run
// folder, counters, checkpoints, rows and progress are its RunSession's (qwm/run/run_session.h).
class StateTrainer {
 public:
  StateTrainer(const RunConfig& config, const TrainOptions& options, ProcessGroup* group);
  TrainSummary run();

 private:
  void load_demos();
  void write_body(torch::serialize::OutputArchive& archive);
  void read_body(torch::serialize::InputArchive& archive);
  void learn(int64_t env_step_count);
  void catch_up();
  bool stopping() const;
  bool draining() const;
  void order_actors(bool stop);
  // The next steps to store, from the actors or the envs; false when the run is over.
  bool next_actor_steps(std::vector<CollectedStep>& steps, ActorLink::Round& round);
  bool next_env_steps(std::vector<CollectedStep>& steps);
  void store(const std::vector<CollectedStep>& steps, const ActorLink::Round& round);
  void evaluate();

  const RunConfig config_;
  const TrainConfig& tc_;
  const TrainOptions& options_;
  ProcessGroup* const group_;
  const EnvFactory make_env_;
  // Collector's seeds: the e-th episode of the run resets with seed_of(seed, episodes, e). With actors,
  // the envs are theirs (qwm/actor_learner.h) and this process steps none.
  Collector collector_;
  const int64_t state_dim_, action_dim_;
  std::unique_ptr<ActorLink> actors_;
  std::vector<int64_t> actor_episodes_;  // per rank, the episodes it has played
  std::unique_ptr<Agent> agent_;
  // train.overlap: an acting copy of the agent, refreshed from the learning one after every step.
  // Each side runs on one LibTorch thread: a learner on two OpenMP threads beside the acting thread
  // oversubscribes the two cores (docs/performance.md, "Training loop").
  std::unique_ptr<Agent> acting_agent_;
  std::unique_ptr<BackgroundWorker> learner_;
  std::optional<ThreadCountScope> acting_threads_;
  std::unique_ptr<QwmPolicy> policy_;
  std::optional<ReplayBuffer> replay_;
  RunSession session_;
  Metrics last_update_;
  int64_t owed_learning_ = 0;   // train.overlap: the learning owed for the last step's env steps
  bool restart_actors_ = true;  // the actors' first orders, and those after a checkpoint
  int64_t rounds_ = 0;          // since the actors last restarted
};

StateTrainer::StateTrainer(const RunConfig& config, const TrainOptions& options, ProcessGroup* group)
    : config_(config),
      tc_(config_.train),
      options_(options),
      group_(group),
      make_env_(options.make_env ? options.make_env : task_env_factory(config_)),
      collector_(make_env_, group != nullptr ? 1 : static_cast<int>(tc_.num_envs), config_.replay.obs_keys,
                 seed_of(static_cast<uint64_t>(config_.seed), SeedStream::episodes()), 0),
      state_dim_(collector_.state_dim()),
      action_dim_(collector_.action_dim()),
      session_(config_, RunKind::State) {
  if (group_ != nullptr) {
    actors_ = std::make_unique<ActorLink>(*group_, static_cast<int>(tc_.num_envs), state_dim_, action_dim_);
    actor_episodes_.assign(static_cast<size_t>(group_->world_size()), 0);
  }
  agent_ = naming_out_of_memory(kNetworkSizes, [&] { return make_agent(config_, state_dim_, action_dim_); });
  if (tc_.overlap) {
    acting_agent_ = naming_out_of_memory(kNetworkSizes, [&] { return make_agent(config_, state_dim_, action_dim_); });
    acting_agent_->generator().set_current_seed(seed_of(static_cast<uint64_t>(config_.seed), SeedStream::acting_agent()));
    learner_ = std::make_unique<BackgroundWorker>(1);
    acting_threads_.emplace(1);
  }
  policy_ = make_policy(config_, acting_agent_ ? *acting_agent_ : *agent_, state_dim_, action_dim_, make_env_);
  replay_.emplace(naming_out_of_memory("replay.capacity", [&] {
    return ReplayBuffer(config_.replay.capacity, state_dim_, action_dim_, config_.replay.offline_ratio, agent_->device());
  }));
  load_demos();
}

void StateTrainer::load_demos() {
  if (options_.demos) {
    replay_->set_offline(*options_.demos, options_.demo_lengths);
    return;
  }
  if (config_.replay.offline_data.empty()) return;
  auto demos = load_robomimic_demos(config_.replay.offline_data, config_.replay.filter_key, config_.replay.obs_keys);
  if (config_.train.dense_reward) relabel_dense_rewards(demos, config_.replay.offline_data, config_.task);
  if (demos.state_dim() != state_dim_ || demos.action_dim() != action_dim_)
    throw std::runtime_error(fmt::format(
        "demos '{}' have state/action dims {}/{} but task {} has {}/{}: check replay.obs_keys and the task",
        config_.replay.offline_data, demos.state_dim(), demos.action_dim(), config_.task, state_dim_, action_dim_));
  replay_->set_offline(demos.transitions, demos.episode_lengths);
}

void StateTrainer::write_body(torch::serialize::OutputArchive& archive) {
  agent_->save(archive);
  replay_->save(archive);
  if (acting_agent_) archive.write("trainer/acting_generator", acting_agent_->generator().get_state());
  if (actors_) archive.write("trainer/actor_episodes", torch::tensor(actor_episodes_, torch::kLong));
}

void StateTrainer::read_body(torch::serialize::InputArchive& archive) {
  agent_->load(archive);
  replay_->load(archive);
  torch::Tensor acting_generator;
  // A run resumed with train.overlap switched on keeps the fresh acting seed.
  if (acting_agent_ && archive.try_read("trainer/acting_generator", acting_generator))
    acting_agent_->generator().set_state(acting_generator);
  torch::Tensor played;
  const bool had_actors = archive.try_read("trainer/actor_episodes", played);
  const int64_t processes = had_actors ? played.numel() : 1;
  if (processes != static_cast<int64_t>(std::max<size_t>(actor_episodes_.size(), 1)))
    throw std::runtime_error(fmt::format("run '{}' was trained as {} process(es): resume it with WORLD_SIZE={}",
                                         session_.run_dir(), processes, processes));
  if (had_actors) actor_episodes_.assign(played.data_ptr<int64_t>(), played.data_ptr<int64_t>() + played.numel());
}

// One Agent::update (utd critic updates, one actor update) per env step from train.start_steps on.
void StateTrainer::learn(int64_t env_step_count) {
  if (replay_->online().size() + replay_->offline().size() == 0) return;
  for (int64_t i = 0; i < env_step_count; ++i) {
    last_update_ = naming_out_of_memory("train.batch (x train.utd) or the network sizes", [&] {
      return agent_->update(agent_->sample_updates(*replay_, tc_.batch, tc_.utd), tc_.utd);
    });
    session_.count_updates(tc_.utd);
  }
}

// train.overlap: the learning owed, done now (the loop waits for every env's episode to end).
void StateTrainer::catch_up() {
  learn(std::exchange(owed_learning_, 0));
  if (acting_agent_) copy_networks(*agent_, *acting_agent_);
}

// A stop request (qwm/runtime.h) drains like the end of the run; with actors it is not read.
bool StateTrainer::stopping() const { return !actors_ && stop_requested(); }

// Checkpoints and the end of the run wait for every env's episode to end, so a checkpoint
// never cuts an episode and a resumed run starts where the uninterrupted one stood.
bool StateTrainer::draining() const {
  return stopping() || session_.env_steps() >= tc_.env_steps || session_.checkpoint_due();
}

void StateTrainer::order_actors(bool stop) {
  const bool restart = std::exchange(restart_actors_, false);
  if (restart) rounds_ = 0;
  const bool weights = rounds_++ % tc_.actor_sync_every == 0;
  actors_->send_orders({draining(), stop, restart, weights, session_.env_steps(), actor_episodes_}, *agent_);
}

bool StateTrainer::next_actor_steps(std::vector<CollectedStep>& steps, ActorLink::Round& round) {
  for (;;) {
    round = actors_->receive_round();
    if (!round.all_idle) break;
    // They drained: the end of the run, or a checkpoint between their episodes.
    const bool over = session_.env_steps() >= tc_.env_steps;
    if (!over) session_.checkpoint([this](auto& archive) { write_body(archive); });
    restart_actors_ = true;
    order_actors(over);
    if (over) return false;
  }
  steps = std::move(round.steps);
  return true;
}

bool StateTrainer::next_env_steps(std::vector<CollectedStep>& steps) {
  for (;;) {
    if (!draining()) collector_.start_idle_envs();
    if (collector_.live_envs() > 0) break;
    catch_up();
    if (session_.env_steps() >= tc_.env_steps || stopping()) return false;
    session_.checkpoint([this](auto& archive) { write_body(archive); });
  }
  const auto states = collector_.live_states();
  if (learner_) learner_->start([this, owed = std::exchange(owed_learning_, 0)] { learn(owed); });
  try {
    steps = collector_.step(policy_->act(
        states, ActMode::Sample, collector_.live_episodes(),
        policy_->needs_simulator_states() ? collector_.live_simulator_states() : torch::Tensor()));
  } catch (...) {
    if (learner_) learner_->wait();
    throw;
  }
  if (learner_) {
    learner_->wait();
    copy_networks(*agent_, *acting_agent_);
  }
  return true;
}

void StateTrainer::store(const std::vector<CollectedStep>& steps, const ActorLink::Round& round) {
  for (size_t i = 0; i < steps.size(); ++i) {
    const auto& step = steps[i];
    session_.count_env_step();
    // One stream per env of every process, so that the replay links each episode's steps.
    const int stream = (actors_ ? round.ranks[i] : 0) * static_cast<int>(tc_.num_envs) + step.env;
    if (step.unstable) replay_->end_episode(stream);
    if (!step.unstable) {
      replay_->add(row_tensor(step.state), row_tensor(step.action), step.reward, row_tensor(step.next_state),
                   step.terminated, {stream, step.episode_over()});
      if (options_.on_env_step)
        options_.on_env_step({step.state, step.action, step.next_state, step.reward, step.terminated, step.truncated});
    }
    if (step.episode_over()) {
      if (actors_) ++actor_episodes_[static_cast<size_t>(round.ranks[i])];
      session_.episode_ended(step.success);
    }
  }
}

void StateTrainer::evaluate() {
  EvalOptions eval_options;
  eval_options.episodes = static_cast<int>(tc_.eval_episodes);
  eval_options.parallel = static_cast<int>(tc_.eval_parallel);
  // The agent evaluated is the acting copy with train.overlap (the policy acts with it).
  session_.record_eval(qwm::evaluate(*policy_, make_env_, config_.replay.obs_keys, eval_options),
                       [this](auto& archive) { (acting_agent_ ? *acting_agent_ : *agent_).save(archive); });
}

TrainSummary StateTrainer::run() {
  session_.open(options_.resume, [this](auto& archive) { read_body(archive); });
  if (options_.resume) collector_.restart_seeds_at(session_.episodes());
  if (acting_agent_) copy_networks(*agent_, *acting_agent_);
  if (actors_) order_actors(false);
  for (;;) {
    std::vector<CollectedStep> steps;
    ActorLink::Round round;
    if (!(actors_ ? next_actor_steps(steps, round) : next_env_steps(steps))) break;
    const int64_t steps_before = session_.env_steps();
    store(steps, round);
    if (actors_) order_actors(false);  // they act on these weights while this process learns
    const int64_t learning_steps = std::max<int64_t>(0, session_.env_steps() - std::max(steps_before, tc_.start_steps - 1));
    if (learner_) owed_learning_ += learning_steps;
    else learn(learning_steps);
    session_.after_steps(steps_before, last_update_, [this] { evaluate(); });
  }
  auto summary = session_.finish([this] { evaluate(); }, [this](auto& archive) { write_body(archive); });
  if (options_.on_finish) options_.on_finish(*replay_);
  return summary;
}

}  // namespace

TrainSummary train(const RunConfig& config, const TrainOptions& options) {
  ProcessGroup* group = options.group != nullptr && options.group->world_size() > 1 ? options.group : nullptr;
  if (group != nullptr && config.train.overlap)
    throw std::invalid_argument("train.overlap is for one process: with several, the actors act while rank 0 learns");
  if (group != nullptr && group->rank() > 0) {
    TrainSummary summary;
    summary.run_dir = (fs::path(config.runs_dir) / config.run_name()).string();
    summary.env_steps = run_actor(config, options, *group);
    return summary;
  }
  return StateTrainer(config, options, group).run();
}

LoadedRun load_run_agent(const std::string& run_dir, const std::vector<std::string>& overrides,
                         const std::string& checkpoint) {
  check_checkpoint_name(checkpoint);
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
  load_run_checkpoint(run_dir, RunKind::State, [&](torch::serialize::InputArchive& archive) { run.agent->load(archive); },
                      checkpoint);
  return run;
}

}  // namespace qwm
