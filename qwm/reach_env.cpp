#include "qwm/reach_env.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include <torch/torch.h>

namespace qwm {

ReachEnv::ReachEnv(int horizon) : horizon_(horizon > 0 ? horizon : 30) {}

envs::Observation ReachEnv::reset(uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  x_ = uniform(rng);
  goal_ = 0.8 * uniform(rng);
  steps_ = 0;
  done_ = false;
  success_ = false;
  return observe();
}

envs::StepResult ReachEnv::step(const std::vector<double>& action) {
  if (done_) throw std::logic_error("reach1d: step after the episode ended: call reset first");
  if (action.size() != 1) throw std::invalid_argument("reach1d: the action has 1 dimension");
  const double a = std::isfinite(action[0]) ? std::clamp(action[0], -1.0, 1.0) : 0.0;
  x_ = std::clamp(x_ + 0.2 * a, -1.0, 1.0);
  ++steps_;
  envs::StepResult result;
  success_ = std::abs(x_ - goal_) < 0.1;
  result.success = success_;
  result.reward = success_ ? 1.0 : 0.0;
  result.terminated = success_;
  result.truncated = !success_ && steps_ >= horizon_;
  done_ = result.terminated || result.truncated;
  result.obs = observe();
  return result;
}

std::vector<envs::ArraySpec> ReachEnv::observation_spec() const { return {{"state", {2}, false}}; }

envs::Observation ReachEnv::observe() {
  envs::Observation obs;
  obs.low_dim.push_back({"state", {x_, goal_}});
  return obs;
}

envs::Image ReachEnv::render(const std::string& camera, int width, int height) {
  // A strip: the goal in green, the point in white.
  envs::Image image;
  image.width = width;
  image.height = height;
  image.pixels.assign(static_cast<size_t>(width * height * 3), 0);
  (void)camera;
  auto column = [&](double v) { return std::clamp(static_cast<int>((v + 1) / 2 * (width - 1)), 0, width - 1); };
  for (int y = 0; y < height; ++y) {
    image.pixels[static_cast<size_t>((y * width + column(goal_)) * 3 + 1)] = 255;
    for (int c = 0; c < 3; ++c) image.pixels[static_cast<size_t>((y * width + column(x_)) * 3 + c)] = 255;
  }
  return image;
}

void ReachEnv::set_state(const std::vector<double>& state) {
  if (state.size() != 2) throw std::invalid_argument("reach1d: a state is [x, goal]");
  x_ = state[0];
  goal_ = state[1];
}

std::vector<double> ReachEnv::expert_action(const envs::Observation& obs) {
  const auto& s = obs.at("state");
  return {std::clamp((s[1] - s[0]) / 0.2, -1.0, 1.0)};
}

DemoData reach_expert_demos(int episodes, uint64_t seed, int horizon) {
  ReachEnv env(horizon);
  std::vector<float> obs, actions, rewards, next_obs, terminals;
  DemoData demos;
  int64_t row = 0;
  for (int e = 0; e < episodes; ++e) {
    auto o = env.reset(seed + static_cast<uint64_t>(e));
    const int64_t start = row;
    for (;;) {
      const auto a = ReachEnv::expert_action(o);
      const auto step = env.step(a);
      for (double v : o.at("state")) obs.push_back(static_cast<float>(v));
      for (double v : step.obs.at("state")) next_obs.push_back(static_cast<float>(v));
      actions.push_back(static_cast<float>(a[0]));
      rewards.push_back(static_cast<float>(step.reward));
      terminals.push_back(step.terminated ? 1.f : 0.f);
      ++row;
      o = step.obs;
      if (step.terminated || step.truncated) break;
    }
    demos.episode_starts.push_back(start);
    demos.episode_lengths.push_back(row - start);
    demos.demo_names.push_back("demo_" + std::to_string(e));
  }
  demos.transitions = {torch::tensor(obs).reshape({row, 2}), torch::tensor(actions).reshape({row, 1}),
                       torch::tensor(rewards), torch::tensor(next_obs).reshape({row, 2}), torch::tensor(terminals)};
  return demos;
}

}  // namespace qwm
