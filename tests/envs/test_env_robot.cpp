// The arm + gripper model: kinematics, masses, limits and the MuJoCo error hooks.
#include <gtest/gtest.h>

#include <cmath>

#include "envs/env.h"
#include "envs/robot.h"
#include "envs/task_env.h"
#include "test_env_strict.h"

namespace qwm::envs {
namespace {

using testing::MujocoStrictTest;

class RobotModelTest : public MujocoStrictTest {};

TEST_F(RobotModelTest, MujocoErrorsBecomeExceptions) {
  install_mujoco_handlers();
  EXPECT_THROW(mju_error("synthetic failure"), std::runtime_error);
  EXPECT_THROW(compile_model("<mujoco><worldbody><geom type='box'/></worldbody></mujoco>"),
               std::runtime_error);
}

TEST_F(RobotModelTest, MassesLimitsAndTorqueRanges) {
  auto env = make_env("lift", {});
  const mjModel* m = env->model();
  const double expected_mass[] = {4, 3, 3, 2, 2, 2, 1.5, 0.5};
  for (int i = 0; i < 8; ++i) {
    std::string name = "robot0_link" + std::to_string(i);
    EXPECT_NEAR(m->body_mass[require_id(m, mjOBJ_BODY, name)], expected_mass[i], 1e-12) << name;
  }
  EXPECT_NEAR(m->body_mass[require_id(m, mjOBJ_BODY, kHandBody)], 0.5, 1e-12);
  const double low[] = {-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973};
  const double high[] = {2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973};
  const double damping[] = {0.1, 0.1, 0.1, 0.1, 0.1, 0.01, 0.01};
  for (int i = 0; i < 7; ++i) {
    int joint = require_id(m, mjOBJ_JOINT, kArmJointNames[i]);
    EXPECT_TRUE(m->jnt_limited[joint]);
    EXPECT_DOUBLE_EQ(m->jnt_range[2 * joint], low[i]);
    EXPECT_DOUBLE_EQ(m->jnt_range[2 * joint + 1], high[i]);
    EXPECT_DOUBLE_EQ(m->dof_damping[m->jnt_dofadr[joint]], damping[i]);
    int motor = require_id(m, mjOBJ_ACTUATOR, kArmMotorNames[i]);
    EXPECT_DOUBLE_EQ(m->actuator_ctrlrange[2 * motor + 1], RobotLayout::kTorqueLimit[i]);
    EXPECT_DOUBLE_EQ(m->actuator_ctrlrange[2 * motor], -RobotLayout::kTorqueLimit[i]);
  }
  EXPECT_DOUBLE_EQ(m->opt.timestep, 0.002);
  EXPECT_DOUBLE_EQ(m->opt.impratio, 20);
  EXPECT_EQ(m->opt.cone, mjCONE_ELLIPTIC);
  require_id(m, mjOBJ_CAMERA, "agentview");
  require_id(m, mjOBJ_CAMERA, "robot0_eye_in_hand");
}

// With every joint at zero the Panda is a straight column: the flange sits at
// z = 0.333 + 0.316 + 0.384 - 0.107 above the base (link4/5 x offsets cancel, link7 is 0.088
// forward), and the grip site 0.097 further along the hand's z, pointing down.
TEST_F(RobotModelTest, ZeroPoseForwardKinematics) {
  auto env = make_env("lift", {});
  env->reset(1);
  mjData* d = env->data();
  const mjModel* m = env->model();
  for (int i = 0; i < 7; ++i) d->qpos[m->jnt_qposadr[require_id(m, mjOBJ_JOINT, kArmJointNames[i])]] = 0;
  mj_forward(m, d);
  auto hand = env->body_pos(kHandBody);
  EXPECT_NEAR(hand[0], -0.56 + 0.088, 1e-9);
  EXPECT_NEAR(hand[1], 0.0, 1e-9);
  EXPECT_NEAR(hand[2], 0.912 + 0.333 + 0.316 + 0.384 - 0.107, 1e-9);
  auto grip = env->site_pos(kGripSite);
  EXPECT_NEAR(grip[2], hand[2] - 0.097, 1e-9);
}

TEST_F(RobotModelTest, HomePoseGripperPointsDownAboveTable) {
  EnvOptions options;
  options.reset_noise = false;
  auto env = make_env("lift", options);
  env->reset(0);
  auto grip = env->site_pos(kGripSite);
  auto rot = env->site_xmat(kGripSite);
  EXPECT_GT(grip[2], 0.9);
  EXPECT_LT(grip[2], 1.1);
  EXPECT_NEAR(rot[8], -1.0, 0.02) << "the gripper's z axis should point down at home";
  // The fingers open along world y at home.
  auto left = env->body_pos(kFingerBodies[0]);
  auto right = env->body_pos(kFingerBodies[1]);
  EXPECT_NEAR(std::abs(left[1] - right[1]), 2 * RobotLayout::kFingerInitial, 2e-3);
}

}  // namespace
}  // namespace qwm::envs
