#include "qwm/world_model_bounds.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "qwm/trainer.h"  // observation_vector

namespace qwm {
namespace {

// [B, ...] -> k copies of every row, [B, k, ...].
torch::Tensor copies(const torch::Tensor& t, int64_t k) {
  std::vector<int64_t> shape(t.sizes().begin(), t.sizes().end());
  shape.insert(shape.begin() + 1, k);
  return t.unsqueeze(1).expand(shape).contiguous();
}

}  // namespace

search::State IdentityWorldModel::step(const search::State& states, const torch::Tensor& actions, int64_t k,
                                       at::Generator& generator) {
  (void)actions;
  (void)generator;
  search::State out;
  for (const auto& member : states.tensors) out.tensors.push_back(copies(member, k));
  return out;
}

std::vector<double> simulator_state(const envs::Env& env) {
  auto state = env.get_state();
  const auto hidden = env.get_hidden_state();
  state.insert(state.end(), hidden.begin(), hidden.end());
  return state;
}

torch::Tensor simulator_states(const std::vector<const envs::Env*>& envs) {
  std::vector<std::vector<double>> rows;
  for (const auto* env : envs) rows.push_back(simulator_state(*env));
  const int64_t width = rows.empty() ? 0 : static_cast<int64_t>(rows[0].size());
  auto out = torch::empty({static_cast<int64_t>(rows.size()), width}, torch::kFloat64);
  for (size_t i = 0; i < rows.size(); ++i) {
    if (static_cast<int64_t>(rows[i].size()) != width)
      throw std::invalid_argument("simulator_states: the envs' simulator states differ in size (envs of one task only)");
    std::copy(rows[i].begin(), rows[i].end(), out.data_ptr<double>() + static_cast<int64_t>(i) * width);
  }
  return out;
}

SimulatorWorldModel::SimulatorWorldModel(std::unique_ptr<envs::Env> env, std::vector<std::string> obs_keys)
    : env_(std::move(env)), obs_keys_(std::move(obs_keys)) {
  if (!env_) throw std::invalid_argument("SimulatorWorldModel needs an env");
  observation_size_ = static_cast<int64_t>(observation_vector(env_->reset(0), obs_keys_).size());
  episode_over_ = false;
  state_size_ = static_cast<int64_t>(env_->get_state().size());
  width_ = static_cast<int64_t>(simulator_state(*env_).size());
}

void SimulatorWorldModel::check(const search::State& states, const torch::Tensor& actions) const {
  if (states.size() != 2)
    throw std::invalid_argument(fmt::format(
        "world_model.kind = simulator needs search states of 2 members (the state vector and the simulator state), "
        "got {}: the policy must be given the envs' simulator states (QwmPolicy::decide)",
        states.size()));
  const auto& simulator = states[1];
  if (simulator.dim() != 2 || simulator.size(1) != width_)
    throw std::invalid_argument(fmt::format(
        "world_model.kind = simulator: simulator state rows of shape {} for the {} env's {} values "
        "(get_state {} + hidden {}): were they read from another task?",
        fmt::join(simulator.sizes(), "x"), env_->name(), width_, state_size_, width_ - state_size_));
  if (actions.dim() != 2 || actions.size(0) != simulator.size(0) || actions.size(1) != env_->action_dim())
    throw std::invalid_argument(fmt::format("world_model.kind = simulator: actions of shape {} for {} rows of the "
                                            "{}-D action of {}", fmt::join(actions.sizes(), "x"), simulator.size(0),
                                            env_->action_dim(), env_->name()));
}

search::State SimulatorWorldModel::step(const search::State& states, const torch::Tensor& actions, int64_t k,
                                        at::Generator& generator) {
  (void)generator;
  check(states, actions);
  const int64_t rows = states.batch_size();
  const auto simulator = states[1].to(torch::kCPU, torch::kFloat64).contiguous();
  const auto a = actions.to(torch::kCPU, torch::kFloat64).contiguous();
  auto next_states = torch::empty({rows, observation_size_}, torch::kFloat32);
  auto next_simulator = torch::empty({rows, width_}, torch::kFloat64);
  for (int64_t r = 0; r < rows; ++r)
    step_row(simulator.data_ptr<double>() + r * width_, a.data_ptr<double>() + r * a.size(1),
             next_states.data_ptr<float>() + r * observation_size_, next_simulator.data_ptr<double>() + r * width_);
  return search::State({copies(next_states.to(states[0].options()), k), copies(next_simulator.to(states[1].options()), k)});
}

void restore_simulator_state(envs::Env& env, const double* row, int64_t state_size, int64_t width) {
  env.set_state({row, row + state_size});
  env.set_hidden_state({row + state_size, row + width});
}

void SimulatorWorldModel::restore(const double* row) {
  if (episode_over_) {
    env_->reset(0);
    episode_over_ = false;
  }
  restore_simulator_state(*env_, row, state_size_, width_);
}

void SimulatorWorldModel::step_row(const double* row, const double* action, float* next_state,
                                   double* next_simulator_state) {
  const int action_dim = env_->action_dim();
  if (!std::all_of(action, action + action_dim, [](double v) { return std::isfinite(v); })) {
    std::fill(next_state, next_state + observation_size_, std::numeric_limits<float>::quiet_NaN());
    std::copy(row, row + width_, next_simulator_state);
    return;
  }
  restore(row);
  const auto result = env_->step({action, action + action_dim});
  // Success (sparse reward), the horizon or an instability ends the oracle env's episode; the node
  // itself may still be stepped again, from its own row, after a reset.
  episode_over_ = result.terminated || result.truncated || result.unstable;
  const auto observed = observation_vector(result.obs, obs_keys_);
  std::copy(observed.begin(), observed.end(), next_state);
  const auto next = simulator_state(*env_);
  std::copy(next.begin(), next.end(), next_simulator_state);
  ++rows_stepped_;
}

}  // namespace qwm
