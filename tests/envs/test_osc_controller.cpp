// OSC_POSE controller and gripper state machine, driven through the lift scene.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>

#include "envs/env.h"
#include "envs/osc_controller.h"
#include "envs/robot.h"
#include "test_env_strict.h"

namespace qwm::envs {
namespace {

using testing::MujocoStrictTest;
using RowMat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;

std::unique_ptr<Env> quiet_lift() {
  EnvOptions options;
  options.reset_noise = false;
  options.horizon = 1000;
  auto env = make_env("lift", options);
  env->reset(0);
  return env;
}

Eigen::Vector3d grip_pos(const Env& env) {
  auto p = env.site_pos(kGripSite);
  return {p[0], p[1], p[2]};
}
Eigen::Matrix3d grip_rot(const Env& env) {
  auto r = env.site_xmat(kGripSite);
  return Eigen::Map<const RowMat3>(r.data());
}

class OscTest : public MujocoStrictTest {};

// Closed loop through the action interface: 40 actions (2 s) towards a pose 10 cm away and
// rotated 20 degrees about z.
TEST_F(OscTest, ReachesPoseTenCentimetresAwayInTwoSeconds) {
  auto env = quiet_lift();
  const Eigen::Vector3d target = grip_pos(*env) + Eigen::Vector3d(0.0, 0.08, -0.06);
  const Eigen::Matrix3d target_rot =
      Eigen::AngleAxisd(20 * M_PI / 180, Eigen::Vector3d::UnitZ()).toRotationMatrix() * grip_rot(*env);
  for (int step = 0; step < 40; ++step) {
    Eigen::Vector3d dpos = (target - grip_pos(*env)) / 0.05;
    Eigen::AngleAxisd err(target_rot * grip_rot(*env).transpose());
    Eigen::Vector3d drot = err.axis() * err.angle() / 0.5;
    std::vector<double> action = {dpos[0], dpos[1], dpos[2], drot[0], drot[1], drot[2], 0.0};
    env->step(action);
  }
  EXPECT_LT((target - grip_pos(*env)).norm(), 0.005);
  Eigen::AngleAxisd final_err(target_rot * grip_rot(*env).transpose());
  EXPECT_LT(final_err.angle() * 180 / M_PI, 3.0);
}

TEST_F(OscTest, ZeroActionHoldsPosition) {
  auto env = quiet_lift();
  const Eigen::Vector3d start = grip_pos(*env);
  const Eigen::Matrix3d start_rot = grip_rot(*env);
  std::vector<double> zero(7, 0.0);
  for (int step = 0; step < 40; ++step) env->step(zero);
  EXPECT_LT((grip_pos(*env) - start).norm(), 0.002);
  EXPECT_LT(Eigen::AngleAxisd(start_rot * grip_rot(*env).transpose()).angle(), 0.01);
}

TEST_F(OscTest, GripperClosesAndOpens) {
  auto env = quiet_lift();
  std::vector<double> action(7, 0.0);
  action[6] = 1.0;
  for (int step = 0; step < 15; ++step) env->step(action);
  auto closed = env->observe().at("robot0_gripper_qpos");
  EXPECT_LT(closed[0], 0.002);
  EXPECT_GT(closed[1], -0.002);
  action[6] = -1.0;
  for (int step = 0; step < 15; ++step) env->step(action);
  auto open = env->observe().at("robot0_gripper_qpos");
  EXPECT_GT(open[0], 0.037);
  EXPECT_LT(open[1], -0.037);
}

// Full-scale actions through the env keep applied torques inside the motor ranges (+-80 N m
// joints 1-5, +-12 N m joints 6-7) and finger forces inside +-20 N.
TEST_F(OscTest, TorquesRespectLimits) {
  auto env = quiet_lift();
  const mjModel* m = env->model();
  std::vector<double> action = {1, -1, 1, 1, 1, -1, 1};
  for (int step = 0; step < 10; ++step) {
    env->step(action);
    for (int i = 0; i < 7; ++i) {
      int motor = require_id(m, mjOBJ_ACTUATOR, kArmMotorNames[i]);
      EXPECT_LE(std::abs(env->data()->actuator_force[motor]), RobotLayout::kTorqueLimit[i] + 1e-9);
    }
    for (auto name : kFingerActuatorNames) {
      EXPECT_LE(std::abs(env->data()->actuator_force[require_id(m, mjOBJ_ACTUATOR, name)]), 20 + 1e-9);
    }
  }
}

// A goal 5 m away (an unclipped action of 100) asks for far more torque than the motors have:
// the controller clips every joint to its range and saturates at least one.
TEST_F(OscTest, ControllerClipsTorquesToMotorRanges) {
  auto env = quiet_lift();
  OscController controller;
  controller.bind(env->model());
  controller.set_nullspace_pose(env->data());
  const double far[7] = {100, -100, 100, 0, 0, 0, 0};
  controller.set_goal(env->data(), far);
  controller.apply_torques(env->data());
  bool saturated = false;
  for (int i = 0; i < 7; ++i) {
    int motor = require_id(env->model(), mjOBJ_ACTUATOR, kArmMotorNames[i]);
    double applied = env->data()->ctrl[motor];
    EXPECT_LE(std::abs(applied), RobotLayout::kTorqueLimit[i]);
    if (std::abs(controller.last_unclipped_torques()[i]) > RobotLayout::kTorqueLimit[i]) {
      saturated = true;
      EXPECT_DOUBLE_EQ(std::abs(applied), RobotLayout::kTorqueLimit[i]);
    }
  }
  EXPECT_TRUE(saturated);
}

// The state machine by hand: 0.01 per substep towards sign(action), linear onto the ranges.
TEST_F(OscTest, GripperStateMachineMapsStateOntoFingerRanges) {
  auto env = quiet_lift();
  GripperStateMachine gripper;
  gripper.bind(env->model());
  mjData* d = env->data();
  const mjModel* m = env->model();
  int f1 = require_id(m, mjOBJ_ACTUATOR, kFingerActuatorNames[0]);
  int f2 = require_id(m, mjOBJ_ACTUATOR, kFingerActuatorNames[1]);
  gripper.reset(0);
  gripper.substep(d, 0.3);
  EXPECT_NEAR(gripper.state(), 0.01, 1e-12);
  EXPECT_NEAR(d->ctrl[f1], 0.02 - 0.0002, 1e-12);
  EXPECT_NEAR(d->ctrl[f2], -0.02 + 0.0002, 1e-12);
  for (int i = 0; i < 300; ++i) gripper.substep(d, 1.0);
  EXPECT_DOUBLE_EQ(gripper.state(), 1.0);
  EXPECT_NEAR(d->ctrl[f1], 0.0, 1e-12);
  EXPECT_NEAR(d->ctrl[f2], 0.0, 1e-12);
  gripper.substep(d, 0.0);
  EXPECT_DOUBLE_EQ(gripper.state(), 1.0);
  for (int i = 0; i < 300; ++i) gripper.substep(d, -0.5);
  EXPECT_NEAR(d->ctrl[f1], 0.04, 1e-12);
  EXPECT_NEAR(d->ctrl[f2], -0.04, 1e-12);
}

}  // namespace
}  // namespace qwm::envs
