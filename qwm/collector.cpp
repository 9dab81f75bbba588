#include "qwm/collector.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

#include <stdexcept>

#include "qwm/trainer.h"  // observation_vector
#include "qwm/world_model_bounds.h"  // simulator_states

namespace qwm {

Collector::Collector(const EnvFactory& make_env, int num_envs, std::vector<std::string> obs_keys, uint64_t seed_base,
                     int64_t first_episode)
    : obs_keys_(std::move(obs_keys)), seed_base_(seed_base), next_episode_(first_episode) {
  if (num_envs < 1) throw std::invalid_argument(fmt::format("train.num_envs must be >= 1, got {}", num_envs));
  for (int i = 0; i < num_envs; ++i) envs_.push_back(make_env());
  state_dim_ = static_cast<int64_t>(observation_vector(envs_[0]->reset(0), obs_keys_).size());
  action_dim_ = envs_[0]->action_dim();
  states_.resize(envs_.size());
  live_.assign(envs_.size(), false);
  succeeded_.assign(envs_.size(), false);
  episodes_.assign(envs_.size(), -1);
}

void Collector::restart_seeds_at(int64_t episode) {
  if (live_envs() > 0) throw std::logic_error("Collector::restart_seeds_at: an episode is still running");
  next_episode_ = episode;
}

void Collector::start_idle_envs() {
  for (size_t i = 0; i < envs_.size(); ++i) {
    if (live_[i]) continue;
    episodes_[i] = next_episode_++;
    states_[i] = observation_vector(envs_[i]->reset(seed_base_ + static_cast<uint64_t>(episodes_[i])), obs_keys_);
    live_[i] = true;
    succeeded_[i] = false;
  }
}

int Collector::live_envs() const {
  int count = 0;
  for (bool live : live_) count += live;
  return count;
}

torch::Tensor Collector::live_simulator_states() const {
  std::vector<const envs::Env*> live;
  for (size_t i = 0; i < envs_.size(); ++i)
    if (live_[i]) live.push_back(envs_[i].get());
  return simulator_states(live);
}

torch::Tensor Collector::live_states() const {
  auto out = torch::empty({live_envs(), state_dim_}, torch::kFloat32);
  float* row = out.data_ptr<float>();
  for (size_t i = 0; i < envs_.size(); ++i) {
    if (!live_[i]) continue;
    std::copy(states_[i].begin(), states_[i].end(), row);
    row += state_dim_;
  }
  return out;
}

std::vector<int64_t> Collector::live_episodes() const {
  std::vector<int64_t> out;
  for (size_t i = 0; i < envs_.size(); ++i)
    if (live_[i]) out.push_back(episodes_[i]);
  return out;
}

std::vector<CollectedStep> Collector::step(const torch::Tensor& actions) {
  const int live = live_envs();
  if (actions.dim() != 2 || actions.size(0) != live || actions.size(1) != action_dim_)
    throw std::invalid_argument(fmt::format("Collector::step needs actions of shape [{}, {}], got [{}]", live,
                                            action_dim_, fmt::join(actions.sizes(), ", ")));
  const auto rows = actions.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  const float* action_data = rows.data_ptr<float>();
  std::vector<CollectedStep> steps;
  for (size_t i = 0; i < envs_.size(); ++i) {
    if (!live_[i]) continue;
    CollectedStep step;
    step.env = static_cast<int>(i);
    step.action.assign(action_data, action_data + action_dim_);
    action_data += action_dim_;
    const auto result = envs_[i]->step(std::vector<double>(step.action.begin(), step.action.end()));
    step.state = std::move(states_[i]);
    step.reward = result.reward;
    step.terminated = result.terminated;
    step.truncated = result.truncated;
    succeeded_[i] = succeeded_[i] || result.success;
    step.success = succeeded_[i];
    step.unstable = result.unstable;
    if (!result.unstable) step.next_state = observation_vector(result.obs, obs_keys_);
    states_[i] = step.next_state;
    live_[i] = !step.episode_over();
    steps.push_back(std::move(step));
  }
  return steps;
}

}  // namespace qwm
