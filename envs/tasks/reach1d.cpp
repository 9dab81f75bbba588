#include "envs/tasks/reach1d.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include "envs/tasks/tasks.h"

namespace qwm::envs {

ReachEnv::ReachEnv(int horizon) : horizon_(horizon > 0 ? horizon : 30) {}

Observation ReachEnv::reset(uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  x_ = uniform(rng);
  goal_ = 0.8 * uniform(rng);
  steps_ = 0;
  done_ = false;
  success_ = false;
  return observe();
}

StepResult ReachEnv::step(const std::vector<double>& action) {
  if (done_) throw std::logic_error("reach1d: step after the episode ended: call reset first");
  if (action.size() != 1) throw std::invalid_argument("reach1d: the action has 1 dimension");
  const double a = std::isfinite(action[0]) ? std::clamp(action[0], -1.0, 1.0) : 0.0;
  x_ = std::clamp(x_ + 0.2 * a, -1.0, 1.0);
  ++steps_;
  StepResult result;
  success_ = std::abs(x_ - goal_) < 0.1;
  result.success = success_;
  result.reward = success_ ? 1.0 : 0.0;
  result.terminated = success_;
  result.truncated = !success_ && steps_ >= horizon_;
  done_ = result.terminated || result.truncated;
  result.obs = observe();
  return result;
}

std::vector<ArraySpec> ReachEnv::observation_spec() const { return {{"state", {2}, false}}; }

Observation ReachEnv::observe() {
  Observation obs;
  obs.low_dim.push_back({"state", {x_, goal_}});
  return obs;
}

Image ReachEnv::render(const std::string& camera, int width, int height) {
  // A strip: the goal in green, the point in white.
  Image image;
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

std::vector<double> ReachEnv::expert_action(const Observation& obs) {
  const auto& s = obs.at("state");
  return {std::clamp((s[1] - s[0]) / 0.2, -1.0, 1.0)};
}

namespace tasks {

std::unique_ptr<Env> make_reach1d(const EnvOptions& options) { return std::make_unique<ReachEnv>(options.horizon); }

}  // namespace tasks

}  // namespace qwm::envs
