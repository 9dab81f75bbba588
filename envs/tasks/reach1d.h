#pragma once
// A one-dimensional reach task (`task: reach1d`) for fast tests and the quick start: a point at x
// in [-1, 1] must reach a goal g; the action is a 1-D velocity, x' = clip(x + 0.2 a, -1, 1). The
// observation "state" is [x, g]. Success (|x' - g| < 0.1) gives reward 1 and ends the episode as a
// TD terminal; the horizon (default 30) truncates. Reset draws x and g uniformly from the seed.
// No MuJoCo model: the raw-access members return null, and render() draws a strip (goal green,
// point white). Registered as "reach1d" (make_env), like the MuJoCo tasks.
#include <cstdint>
#include <string>

#include "envs/env.h"

namespace qwm::envs {

class ReachEnv : public Env {
 public:
  explicit ReachEnv(int horizon = 30);

  const std::string& name() const override { return name_; }
  Observation reset(uint64_t seed) override;
  StepResult step(const std::vector<double>& action) override;
  std::vector<ArraySpec> observation_spec() const override;
  int action_dim() const override { return 1; }
  int horizon() const override { return horizon_; }
  int steps_taken() const override { return steps_; }
  bool success() const override { return success_; }
  Observation observe() override;
  Image render(const std::string& camera, int width, int height) override;
  std::vector<double> get_state() const override { return {x_, goal_}; }
  void set_state(const std::vector<double>& state) override;
  std::string model_xml() const override { return ""; }
  int instability_count() const override { return 0; }
  const mjModel* model() const override { return nullptr; }
  mjData* data() override { return nullptr; }
  const mjData* data() const override { return nullptr; }

  // The scripted expert: full speed towards the goal.
  static std::vector<double> expert_action(const Observation& obs);

 private:
  std::string name_ = "reach1d";
  int horizon_;
  int steps_ = 0;
  bool done_ = true, success_ = false;
  double x_ = 0, goal_ = 0;
};

}  // namespace qwm::envs
