// Lift: pick up a small red cube from the table centre (robosuite Lift).
#include "envs/tasks/tasks.h"

#include "envs/robot.h"
#include "envs/tasks/task_common.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace qwm::envs::tasks {
namespace {

constexpr double kTableTop = 0.8;
constexpr double kNominalHalfSize = 0.021;

bool cube_lifted(const mjData* data, int cube_body) { return data->xpos[3 * cube_body + 2] > kTableTop + 0.04; }

std::string lift_xml(double cube_half) {
  std::string world = table_xml(kTableTop) + fmt::format(R"(
    <body name="cube" pos="0 0 {z}">
      <freejoint name="cube_joint"/>
      <geom name="cube_geom" type="box" size="{h} {h} {h}" density="1000" friction="1 0.005 0.0001" rgba="0.85 0.1 0.1 1"/>
    </body>
)", fmt::arg("z", kTableTop + cube_half), fmt::arg("h", cube_half));
  return scene_xml("qwm_lift", {-0.56, 0.0, 0.912}, "", world);
}

class Lift final : public TaskEnv {
 public:
  explicit Lift(const EnvOptions& options) : TaskEnv("lift", lift_xml(kNominalHalfSize), 400, options) {
    cube_ = free_body("cube");
    cube_geom_ = require_id(model(), mjOBJ_GEOM, "cube_geom");
    // The cube is resized every episode, so this env keeps its own copy of the model.
    model_ = make_model_private();
  }

  std::string model_xml() const override { return lift_xml(half_size_); }

 protected:
  void place_objects(std::mt19937_64& rng, bool randomize) override {
    half_size_ = randomize ? uniform(rng, 0.020, 0.022) : kNominalHalfSize;
    resize_cube(half_size_);
    double x = randomize ? uniform(rng, -0.03, 0.03) : 0.0;
    double y = randomize ? uniform(rng, -0.03, 0.03) : 0.0;
    double yaw = randomize ? uniform(rng, 0.0, 2 * kPi) : 0.0;
    set_free_pose(cube_, {x, y, kTableTop + half_size_}, yaw_quat(yaw));
  }

  bool check_success() const override { return cube_lifted(data(), cube_.body); }
  double dense_reward() const override { return lift_dense_reward(model(), data()); }
  std::vector<double> model_parameters() const override { return {half_size_}; }
  void set_model_parameters(const std::vector<double>& parameters) override {
    if (parameters.at(0) == half_size_) return;  // mj_setConst is the costly part
    half_size_ = parameters[0];
    resize_cube(half_size_);
  }

  int object_dim() const override { return 10; }

  void object_observation(double* out) const override {
    double features[14];
    pose_features(cube_.body, features);
    std::copy(features, features + 7, out);  // cube_pos, cube_quat
    for (int k = 0; k < 3; ++k) out[7 + k] = grip_pos()[k] - features[k];  // gripper_to_cube_pos
  }

 private:
  void resize_cube(double half) {
    const double mass = 1000.0 * 8 * half * half * half;
    const double inertia = mass * 2 * half * half / 3;
    for (int k = 0; k < 3; ++k) {
      model_->geom_size[3 * cube_geom_ + k] = half;
      model_->body_inertia[3 * cube_.body + k] = inertia;
    }
    model_->geom_rbound[cube_geom_] = half * std::sqrt(3.0);
    model_->body_mass[cube_.body] = mass;
    // mj_setConst runs the model at qpos0: keep the reset state around it.
    mjData* d = data();
    std::vector<double> qpos(d->qpos, d->qpos + model_->nq);
    mj_setConst(model_, d);
    std::copy(qpos.begin(), qpos.end(), d->qpos);
    std::fill(d->qvel, d->qvel + model_->nv, 0.0);
  }

  mjModel* model_ = nullptr;
  FreeBody cube_;
  int cube_geom_ = -1;
  double half_size_ = kNominalHalfSize;
};

}  // namespace

double lift_dense_reward(const mjModel* model, const mjData* data) {
  const int cube = require_id(model, mjOBJ_BODY, "cube");
  if (cube_lifted(data, cube)) return 1.0;
  const double* grip = data->site_xpos + 3 * require_id(model, mjOBJ_SITE, kGripSite);
  const double* centre = data->xpos + 3 * cube;
  const double distance = std::sqrt(std::pow(grip[0] - centre[0], 2) + std::pow(grip[1] - centre[1], 2) +
                                    std::pow(grip[2] - centre[2], 2));
  // robosuite's _check_grasp: both fingers (pads included here) touch the cube.
  bool grasped = true;
  for (const char* finger : kFingerBodies) grasped = grasped && bodies_in_contact(model, data, require_id(model, mjOBJ_BODY, finger), cube);
  return (1.0 - std::tanh(10.0 * distance) + (grasped ? 0.25 : 0.0)) / 2.25;
}

std::unique_ptr<Env> make_lift(const EnvOptions& options) { return std::make_unique<Lift>(options); }

}  // namespace qwm::envs::tasks
