#include "qwm/actor_learner.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <memory>

#include "qwm/agent.h"
#include "qwm/distributed.h"
#include "qwm/qwm_policy.h"
#include "qwm/run_config.h"
#include "qwm/runtime.h"
#include "qwm/seed_schedule.h"
#include "qwm/trainer.h"

namespace qwm {
namespace {

// A round of steps on the wire: one float32 tensor [num_envs + 1, width]. Row 0 holds the number of
// steps; each next row one step: state, action, next state, then the scalars below.
enum StepScalar { kReward, kTerminated, kTruncated, kSuccess, kUnstable, kEnv, kStepScalars };
int64_t step_width(int64_t state_dim, int64_t action_dim) { return 2 * state_dim + action_dim + kStepScalars; }

// The orders on the wire: float64 [5 + W] (drain, stop, restart, weights, env_steps, then the
// episodes per rank), then the network tensors if `weights`.
constexpr int64_t kOrderScalars = 5;

torch::Tensor encode_steps(const std::vector<CollectedStep>& steps, int num_envs, int64_t state_dim, int64_t action_dim) {
  auto message = torch::zeros({num_envs + 1, step_width(state_dim, action_dim)}, torch::kFloat32);
  auto rows = message.accessor<float, 2>();
  rows[0][0] = static_cast<float>(steps.size());
  for (size_t i = 0; i < steps.size(); ++i) {
    const auto& step = steps[i];
    auto row = rows[static_cast<int64_t>(i) + 1];
    int64_t c = 0;
    for (float v : step.state) row[c++] = v;
    for (float v : step.action) row[c++] = v;
    for (float v : step.next_state) row[c++] = v;
    const float scalars[kStepScalars] = {static_cast<float>(step.reward), float(step.terminated), float(step.truncated),
                                         float(step.success), float(step.unstable), static_cast<float>(step.env)};
    for (float v : scalars) row[c++] = v;
  }
  return message;
}

std::vector<CollectedStep> decode_steps(const torch::Tensor& message, int64_t state_dim, int64_t action_dim) {
  const auto rows = message.accessor<float, 2>();
  const auto count = static_cast<int64_t>(rows[0][0]);
  if (count < 0 || count >= message.size(0))
    throw DistributedError(fmt::format("an actor sent {} steps, more than its {} envs", count, message.size(0) - 1));
  std::vector<CollectedStep> steps(static_cast<size_t>(count));
  for (int64_t i = 0; i < count; ++i) {
    const auto row = rows[i + 1];
    auto& step = steps[static_cast<size_t>(i)];
    int64_t c = 0;
    for (int64_t j = 0; j < state_dim; ++j) step.state.push_back(row[c++]);
    for (int64_t j = 0; j < action_dim; ++j) step.action.push_back(row[c++]);
    for (int64_t j = 0; j < state_dim; ++j) step.next_state.push_back(row[c++]);
    step.reward = row[c + kReward];
    step.terminated = row[c + kTerminated] != 0;
    step.truncated = row[c + kTruncated] != 0;
    step.success = row[c + kSuccess] != 0;
    step.unstable = row[c + kUnstable] != 0;
    step.env = static_cast<int>(row[c + kEnv]);
  }
  return steps;
}

// An actor that restarts at env step `env_steps` draws from this seed on; a resumed run restarts
// its actors at the same env step, so it acts as the uninterrupted run did.
uint64_t actor_generator_seed(int64_t seed, int rank, int64_t env_steps) {
  return seed_of(static_cast<uint64_t>(seed), SeedStream::actor(rank), static_cast<uint64_t>(env_steps));
}

ActorOrders receive_orders(ProcessGroup& group, Agent& agent) {
  auto header = torch::zeros({kOrderScalars + group.world_size()}, torch::kFloat64);
  group.broadcast({header});
  const auto values = header.accessor<double, 1>();
  ActorOrders orders;
  orders.drain = values[0] != 0;
  orders.stop = values[1] != 0;
  orders.restart = values[2] != 0;
  orders.weights = values[3] != 0;
  orders.env_steps = static_cast<int64_t>(values[4]);
  if (orders.weights) group.broadcast(agent.network_tensors());
  for (int r = 0; r < group.world_size(); ++r) orders.episodes.push_back(static_cast<int64_t>(values[kOrderScalars + r]));
  return orders;
}

}  // namespace

ActorLink::ActorLink(ProcessGroup& group, int num_envs, int64_t state_dim, int64_t action_dim)
    : group_(group), num_envs_(num_envs), state_dim_(state_dim), action_dim_(action_dim) {}

int ActorLink::actors() const { return group_.world_size() - 1; }

ActorLink::Round ActorLink::receive_round() {
  Round round;
  round.all_idle = true;
  auto message = torch::empty({num_envs_ + 1, step_width(state_dim_, action_dim_)}, torch::kFloat32);
  for (int rank = 1; rank < group_.world_size(); ++rank) {
    group_.receive(message, rank);
    for (auto& step : decode_steps(message, state_dim_, action_dim_)) {
      round.steps.push_back(std::move(step));
      round.ranks.push_back(rank);
      round.all_idle = false;
    }
  }
  return round;
}

void ActorLink::send_orders(const ActorOrders& orders, Agent& agent) {
  if (static_cast<int>(orders.episodes.size()) != group_.world_size())
    throw std::invalid_argument("ActorOrders.episodes needs one entry per rank");
  auto header = torch::zeros({kOrderScalars + group_.world_size()}, torch::kFloat64);
  header[0] = double(orders.drain);
  header[1] = double(orders.stop);
  header[2] = double(orders.restart);
  header[3] = double(orders.weights);
  header[4] = static_cast<double>(orders.env_steps);
  for (int r = 0; r < group_.world_size(); ++r) header[kOrderScalars + r] = static_cast<double>(orders.episodes[r]);
  group_.broadcast({header});
  if (orders.weights) group_.broadcast(agent.network_tensors());
}

int64_t run_actor(const RunConfig& config, const TrainOptions& options, ProcessGroup& group) {
  const int rank = group.rank();
  EnvFactory make_env = options.make_env ? options.make_env : task_env_factory(config);
  // Rank r's e-th episode resets with this base + e: apart from every other rank's episodes.
  const uint64_t seed_base = seed_of(static_cast<uint64_t>(config.seed), SeedStream::episodes(rank));
  const int num_envs = static_cast<int>(config.train.num_envs);
  Collector collector(make_env, num_envs, config.replay.obs_keys, seed_base, 0);
  const int64_t state_dim = collector.state_dim(), action_dim = collector.action_dim();
  auto agent = naming_out_of_memory("the network sizes", [&] { return make_agent(config, state_dim, action_dim); });
  auto policy = make_policy(config, *agent, state_dim, action_dim, make_env);

  int64_t produced = 0;
  for (auto orders = receive_orders(group, *agent); !orders.stop; orders = receive_orders(group, *agent)) {
    if (orders.restart) {
      collector.restart_seeds_at(orders.episodes[rank]);
      agent->generator().set_current_seed(actor_generator_seed(config.seed, rank, orders.env_steps));
    }
    if (!orders.drain) collector.start_idle_envs();
    std::vector<CollectedStep> steps;
    if (collector.live_envs() > 0)
      steps = collector.step(policy->act(collector.live_states(), ActMode::Sample, collector.live_episodes(),
                                         policy->needs_simulator_states() ? collector.live_simulator_states()
                                                                          : torch::Tensor()));
    for (const auto& step : steps) {
      ++produced;
      if (!step.unstable && options.on_env_step)
        options.on_env_step({step.state, step.action, step.next_state, step.reward, step.terminated, step.truncated});
    }
    group.send(encode_steps(steps, num_envs, state_dim, action_dim), 0);
  }
  return produced;
}

}  // namespace qwm
