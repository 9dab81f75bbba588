// The four tasks: keys and sizes, seeded resets, success tests on hand-built states, horizon
// truncation versus success termination, instability handling, registry errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "envs/env.h"
#include "envs/robot.h"
#include "test_env_strict.h"

namespace qwm::envs {
namespace {

using testing::MujocoStrictTest;

struct TaskFacts {
  const char* name;
  int object_dim;
  int horizon;
};
const TaskFacts kTasks[] = {{"lift", 10, 400}, {"can", 14, 400}, {"square", 14, 400}, {"tool_hang", 44, 700}};

void set_free_body(Env& env, const std::string& body, std::array<double, 3> pos, std::array<double, 4> quat) {
  const mjModel* m = env.model();
  int joint = m->body_jntadr[require_id(m, mjOBJ_BODY, body)];
  double* q = env.data()->qpos + m->jnt_qposadr[joint];
  std::copy(pos.begin(), pos.end(), q);
  std::copy(quat.begin(), quat.end(), q + 3);
  mj_forward(m, env.data());
}

class TaskTest : public MujocoStrictTest, public ::testing::WithParamInterface<TaskFacts> {};

TEST_P(TaskTest, ObservationKeysSizesAndSpec) {
  auto env = make_env(GetParam().name);
  EXPECT_EQ(env->name(), GetParam().name);
  EXPECT_EQ(env->horizon(), GetParam().horizon);
  EXPECT_EQ(env->action_dim(), 7);
  Observation obs = env->reset(3);
  ASSERT_EQ(obs.low_dim.size(), 4u);
  const char* keys[] = {"robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"};
  const size_t sizes[] = {3, 4, 2, static_cast<size_t>(GetParam().object_dim)};
  auto spec = env->observation_spec();
  ASSERT_EQ(spec.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(obs.low_dim[i].first, keys[i]);
    EXPECT_EQ(obs.low_dim[i].second.size(), sizes[i]);
    EXPECT_EQ(spec[i].key, keys[i]);
    EXPECT_EQ(spec[i].shape, std::vector<int64_t>{static_cast<int64_t>(sizes[i])});
  }
  EXPECT_EQ(obs.flat().size(), 9u + GetParam().object_dim);
  auto quat = obs.at("robot0_eef_quat");
  EXPECT_NEAR(std::hypot(quat[0], quat[1], quat[2]) * std::hypot(quat[0], quat[1], quat[2]) + quat[3] * quat[3], 1.0, 1e-9);
  EXPECT_THROW(obs.at("robot0_joint_pos"), std::invalid_argument);
  EXPECT_EQ(obs.at("robot0_eef_pos")[0], env->site_pos(kGripSite)[0]);
}

TEST_P(TaskTest, SeededResets) {
  auto env = make_env(GetParam().name);
  env->reset(11);
  auto first = env->get_state();
  env->step(std::vector<double>(7, 0.3));
  env->reset(11);
  EXPECT_EQ(env->get_state(), first);
  env->reset(12);
  EXPECT_NE(env->get_state(), first);
  auto other = make_env(GetParam().name);
  other->reset(11);
  EXPECT_EQ(other->get_state(), first);
  EXPECT_FALSE(env->success());
}

TEST_P(TaskTest, NoSuccessAtResetAndStateRoundTrip) {
  auto env = make_env(GetParam().name);
  for (uint64_t seed = 0; seed < 5; ++seed) {
    env->reset(seed);
    EXPECT_FALSE(env->success()) << "seed " << seed;
  }
  auto state = env->get_state();
  EXPECT_EQ(static_cast<int>(state.size()), 1 + env->model()->nq + env->model()->nv);
  auto obs = env->observe().flat();
  env->step(std::vector<double>(7, 0.5));
  env->set_state(state);
  EXPECT_EQ(env->observe().flat(), obs);
  EXPECT_THROW(env->set_state(std::vector<double>(3, 0.0)), std::invalid_argument);
  EXPECT_FALSE(env->model_xml().empty());
}

TEST_P(TaskTest, HorizonTruncatesAndStepAfterEndThrows) {
  EnvOptions options;
  options.horizon = 3;
  auto env = make_env(GetParam().name, options);
  env->reset(0);
  std::vector<double> zero(7, 0.0);
  for (int i = 0; i < 2; ++i) {
    auto r = env->step(zero);
    EXPECT_FALSE(r.truncated || r.terminated);
  }
  auto last = env->step(zero);
  EXPECT_TRUE(last.truncated);
  EXPECT_FALSE(last.terminated);
  EXPECT_EQ(last.reward, 0.0);
  EXPECT_EQ(env->steps_taken(), 3);
  EXPECT_THROW(env->step(zero), std::logic_error);
  env->reset(1);
  EXPECT_THROW(env->step(std::vector<double>(6, 0.0)), std::invalid_argument);
  EXPECT_THROW(env->step({0, 0, NAN, 0, 0, 0, 0}), std::invalid_argument);
}

// The scene starts at rest: a second of zero actions moves no object by more than 2 mm and
// never destabilises the simulator (no initial penetrations, stable stacking of the pieces).
TEST_P(TaskTest, SceneRestsUnderZeroActions) {
  auto env = make_env(GetParam().name);
  env->reset(5);
  const mjModel* m = env->model();
  std::vector<double> before(env->data()->xpos, env->data()->xpos + 3 * m->nbody);
  for (int i = 0; i < 20; ++i) ASSERT_FALSE(env->step(std::vector<double>(7, 0.0)).unstable);
  for (int b = 0; b < m->nbody; ++b) {
    if (m->body_jntadr[b] < 0 || m->jnt_type[m->body_jntadr[b]] != mjJNT_FREE) continue;
    const double* now = env->data()->xpos + 3 * b;
    EXPECT_LT(std::hypot(now[0] - before[3 * b], now[1] - before[3 * b + 1], now[2] - before[3 * b + 2]), 0.002)
        << mj_id2name(m, mjOBJ_BODY, b);
  }
  EXPECT_EQ(env->instability_count(), 0);
}

// Every placement is at rest: over 200 seeded resets, one control step of zero action moves no
// object by more than 2 mm (catches initial penetrations that only some placements produce).
TEST_P(TaskTest, EverySeededPlacementStartsAtRest) {
  auto env = make_env(GetParam().name);
  const mjModel* m = env->model();
  for (uint64_t seed = 0; seed < 200; ++seed) {
    env->reset(seed);
    std::vector<double> before(env->data()->xpos, env->data()->xpos + 3 * m->nbody);
    auto r = env->step(std::vector<double>(7, 0.0));
    ASSERT_FALSE(r.unstable) << "seed " << seed;
    ASSERT_FALSE(r.success) << "seed " << seed;
    for (int b = 0; b < m->nbody; ++b) {
      if (m->body_jntadr[b] < 0 || m->jnt_type[m->body_jntadr[b]] != mjJNT_FREE) continue;
      const double* now = env->data()->xpos + 3 * b;
      ASSERT_LT(std::hypot(now[0] - before[3 * b], now[1] - before[3 * b + 1], now[2] - before[3 * b + 2]), 0.002)
          << mj_id2name(m, mjOBJ_BODY, b) << " at seed " << seed;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllTasks, TaskTest, ::testing::ValuesIn(kTasks),
                         [](const auto& info) { return std::string(info.param.name); });

class TaskSuccessTest : public MujocoStrictTest {};

TEST_F(TaskSuccessTest, LiftCubeAboveTableSucceedsAndTerminates) {
  auto env = make_env("lift");
  env->reset(0);
  set_free_body(*env, "cube", {0, 0, 0.8 + 0.035}, {1, 0, 0, 0});
  EXPECT_FALSE(env->success());
  set_free_body(*env, "cube", {0, 0, 0.9}, {1, 0, 0, 0});
  EXPECT_TRUE(env->success());
  auto r = env->step(std::vector<double>(7, 0.0));  // the cube falls ~1 cm in 0.05 s
  EXPECT_TRUE(r.success);
  EXPECT_TRUE(r.terminated);
  EXPECT_FALSE(r.truncated);
  EXPECT_EQ(r.reward, 1.0);
  // object = cube pos, cube quat (x y z w), eef - cube
  auto object = r.obs.at("object");
  auto eef = r.obs.at("robot0_eef_pos");
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(object[7 + k], eef[k] - object[k], 1e-12);
}

TEST_F(TaskSuccessTest, CanInGoalCellSucceeds) {
  auto env = make_env("can");
  env->reset(0);
  set_free_body(*env, "Can", {0.2, 0.4, 0.84}, {1, 0, 0, 0});
  EXPECT_TRUE(env->success());
  set_free_body(*env, "Can", {0.0, 0.4, 0.84}, {1, 0, 0, 0});  // goal bin, wrong cell
  EXPECT_FALSE(env->success());
  set_free_body(*env, "Can", {0.2, 0.4, 0.95}, {1, 0, 0, 0});  // above the bin
  EXPECT_FALSE(env->success());
  set_free_body(*env, "Can", {0.2, 0.4, 0.84}, {1, 0, 0, 0});
  ASSERT_TRUE(env->success());
  // object obs: position in the eef frame has the eef-to-can distance as its norm.
  auto object = env->observe().at("object");
  auto eef = env->observe().at("robot0_eef_pos");
  double world = std::hypot(object[0] - eef[0], object[1] - eef[1], object[2] - eef[2]);
  EXPECT_NEAR(std::hypot(object[7], object[8], object[9]), world, 1e-9);
}

TEST_F(TaskSuccessTest, SquareNutOnSquarePegSucceeds) {
  auto env = make_env("square");
  env->reset(0);
  set_free_body(*env, "SquareNut", {0.23, 0.1, 0.83}, {1, 0, 0, 0});
  EXPECT_TRUE(env->success());
  set_free_body(*env, "SquareNut", {0.23, -0.1, 0.83}, {1, 0, 0, 0});  // on the round peg
  EXPECT_FALSE(env->success());
  set_free_body(*env, "SquareNut", {0.23, 0.1, 0.96}, {1, 0, 0, 0});  // above the peg
  EXPECT_FALSE(env->success());
}

// Contacts between any geom of body `a` and any geom of body `b`.
int contacts_between(const Env& env, const std::string& a, const std::string& b) {
  const mjModel* m = env.model();
  const mjData* d = env.data();
  const int body_a = require_id(m, mjOBJ_BODY, a), body_b = require_id(m, mjOBJ_BODY, b);
  int count = 0;
  for (int c = 0; c < d->ncon; ++c) {
    const int g1 = m->geom_bodyid[d->contact[c].geom1], g2 = m->geom_bodyid[d->contact[c].geom2];
    if ((g1 == body_a && g2 == body_b) || (g1 == body_b && g2 == body_a)) ++count;
  }
  return count;
}

TEST_F(TaskSuccessTest, ToolHangNeedsFrameInStandAndToolOnHook) {
  auto env = make_env("tool_hang");
  env->reset(0);
  auto mount = env->site_pos("stand_mount_site");
  // Frame upright with its tip on the mount floor, arm along world +x.
  set_free_body(*env, "frame", {mount[0], mount[1], mount[2] + 0.09}, {1, 0, 0, 0});
  auto object = env->observe().at("object");
  EXPECT_EQ(object[42], 1.0);
  EXPECT_EQ(object[43], 0.0);
  EXPECT_FALSE(env->success());
  EXPECT_EQ(contacts_between(*env, "tool", "frame"), 0);
  // The ring threads onto the arm from beyond its free end: coaxial with the arm (ring axis =
  // world x, handle down) and 3 mm above its axis, it passes over the hook and along the arm to
  // its root without touching the frame anywhere: the arm + hook section fits the 2.1 cm hole.
  const auto start = env->site_pos("frame_hook_start"), end = env->site_pos("frame_hook_end");
  ASSERT_NEAR(start[2], end[2], 1e-9);
  ASSERT_GT(end[0] - start[0], 0.07);
  const double s = std::sqrt(0.5);
  const std::array<double, 4> ring_along_x{s, 0, s, 0};
  for (double x = end[0] + 0.03; x > start[0] + 0.004; x -= 0.002) {
    set_free_body(*env, "tool", {x, end[1], end[2] + 0.003}, ring_along_x);
    ASSERT_EQ(contacts_between(*env, "tool", "frame"), 0) << "the ring hits the frame at x = " << x;
  }
  // Lowered 8 mm onto the arm (still not touching it), ring around the middle of the arm.
  set_free_body(*env, "tool", {(start[0] + end[0]) / 2, end[1], end[2] - 0.005}, ring_along_x);
  EXPECT_EQ(contacts_between(*env, "tool", "frame"), 0);
  object = env->observe().at("object");
  EXPECT_EQ(object[43], 1.0);
  EXPECT_TRUE(env->success());
  // The assembled state is physically consistent: with the arm gravity-compensated, the ring
  // drops onto the arm and hangs there, the frame stays in the mount, a success for 1 s.
  const mjModel* m = env->model();
  mjData* d = env->data();
  const auto state = env->get_state();
  for (int i = 0; i < 500; ++i) {
    mj_step1(m, d);
    for (int a = 0; a < 7; ++a) d->ctrl[a] = d->qfrc_bias[m->jnt_dofadr[m->actuator_trnid[2 * a]]];
    mj_step2(m, d);
  }
  mj_forward(m, d);
  EXPECT_TRUE(env->success()) << "the hung tool fell off or the frame tipped over";
  EXPECT_GT(contacts_between(*env, "tool", "frame"), 0) << "the ring should rest on the arm";
  // Resting on the 4 mm arm, the ring centre hangs inner radius - arm radius = 6.5 mm below the
  // arm's axis (measured across the line through the hook sites: the frame leans in the mount).
  const double* ring = d->xpos + 3 * require_id(m, mjOBJ_BODY, "tool");
  const auto a = env->site_pos("frame_hook_start"), b = env->site_pos("frame_hook_end");
  const double t = ((ring[0] - a[0]) * (b[0] - a[0]) + (ring[2] - a[2]) * (b[2] - a[2])) /
                   ((b[0] - a[0]) * (b[0] - a[0]) + (b[2] - a[2]) * (b[2] - a[2]));
  EXPECT_GT(t, 0.1);
  EXPECT_NEAR(a[2] + t * (b[2] - a[2]) - ring[2], 0.0065, 0.0015);
  env->set_state(state);
  // Tilted frame (20 degrees about y): not assembled.
  const double half = 10 * M_PI / 180;
  set_free_body(*env, "frame", {mount[0], mount[1], mount[2] + 0.09}, {std::cos(half), 0, std::sin(half), 0});
  EXPECT_EQ(env->observe().at("object")[42], 0.0);
  EXPECT_FALSE(env->success());
}

// Simulator blow-up ends the episode cleanly: no crash, unstable flag, a count, finite obs.
TEST(TaskInstability, HugeVelocityEndsEpisodeAsUnstable) {
  auto env = make_env("lift");
  env->reset(0);
  const mjModel* m = env->model();
  int joint = m->body_jntadr[require_id(m, mjOBJ_BODY, "cube")];
  for (int k = 0; k < 6; ++k) env->data()->qvel[m->jnt_dofadr[joint] + k] = 1e30;
  auto r = env->step(std::vector<double>(7, 0.0));
  EXPECT_TRUE(r.unstable);
  EXPECT_TRUE(r.truncated);
  EXPECT_FALSE(r.terminated);
  EXPECT_EQ(env->instability_count(), 1);
  for (double v : r.obs.flat()) EXPECT_TRUE(std::isfinite(v));
  EXPECT_THROW(env->step(std::vector<double>(7, 0.0)), std::logic_error);
  env->reset(1);
  auto next = env->step(std::vector<double>(7, 0.0));
  EXPECT_FALSE(next.unstable);
}

// MuJoCo's own errors are their own type, and one raised inside a step (here: no stack left for
// the step's scratch memory) ends the episode as an instability, like a blow-up.
TEST(TaskInstability, AMujocoErrorInsideTheStepEndsTheEpisodeAsUnstable) {
  auto env = make_env("lift");
  env->reset(0);
  EXPECT_THROW(mju_error("raised by the test"), MujocoError);
  env->data()->pstack = env->data()->nstack;  // the step's first stack allocation fails
  auto r = env->step(std::vector<double>(7, 0.0));
  EXPECT_TRUE(r.unstable);
  EXPECT_EQ(env->instability_count(), 1);
  env->reset(1);  // mj_resetData frees the stack again
  EXPECT_FALSE(env->step(std::vector<double>(7, 0.0)).unstable);
}

// End to end through the action interface: open, go above the cube, descend, close, lift.
TEST_F(TaskSuccessTest, ScriptedGraspLiftsTheCube) {
  auto env = make_env("lift");
  env->reset(2);
  const auto cube = env->body_pos("cube");
  StepResult last;
  auto move_to = [&](std::array<double, 3> target, double grip, int steps) {
    for (int i = 0; i < steps && !last.terminated; ++i) {
      auto p = env->site_pos(kGripSite);
      std::vector<double> action(7, 0.0);
      for (int k = 0; k < 3; ++k) action[k] = std::clamp((target[k] - p[k]) / 0.05, -1.0, 1.0);
      action[6] = grip;
      last = env->step(action);
    }
  };
  move_to({cube[0], cube[1], cube[2] + 0.1}, -1, 25);
  move_to({cube[0], cube[1], cube[2] - 0.005}, -1, 20);
  move_to({cube[0], cube[1], cube[2] - 0.005}, 1, 10);
  EXPECT_FALSE(last.terminated);
  move_to({cube[0], cube[1], cube[2] + 0.15}, 1, 30);
  EXPECT_TRUE(last.terminated);
  EXPECT_EQ(last.reward, 1.0);
  EXPECT_LT(env->steps_taken(), 85);
}

// Camera observations come from the OSMesa renderer: right size, and not a blank picture.
TEST_F(TaskSuccessTest, CameraObservationsAreRendered) {
  EnvOptions options;
  options.cameras = {"agentview", "robot0_eye_in_hand"};
  options.image_width = 48;
  options.image_height = 32;
  auto env = make_env("lift", options);
  Observation obs = env->reset(0);
  ASSERT_EQ(obs.images.size(), 2u);
  auto spec = env->observation_spec();
  ASSERT_EQ(spec.size(), 6u);
  EXPECT_EQ(spec[4].key, "agentview_image");
  EXPECT_EQ(spec[4].shape, (std::vector<int64_t>{32, 48, 3}));
  for (const auto& key : {"agentview_image", "robot0_eye_in_hand_image"}) {
    const Image& image = obs.image(key);
    EXPECT_EQ(image.width, 48);
    EXPECT_EQ(image.height, 32);
    ASSERT_EQ(image.pixels.size(), 48u * 32u * 3u);
    auto [low, high] = std::minmax_element(image.pixels.begin(), image.pixels.end());
    EXPECT_GT(*high - *low, 30) << key << " looks blank";
  }
  EXPECT_THROW(env->render("no_such_camera", 8, 8), std::invalid_argument);
}

TEST(TaskRegistry, UnknownNameListsValidNames) {
  const auto names = env_names();  // the registry's (tests/envs/test_task_registry.cpp)
  for (const auto& task : kTasks) EXPECT_NE(std::find(names.begin(), names.end(), task.name), names.end()) << task.name;
  try {
    make_env("lfit");
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& error) {
    std::string message = error.what();
    EXPECT_NE(message.find("lfit"), std::string::npos);
    EXPECT_NE(message.find("tool_hang"), std::string::npos);
  }
  EnvOptions bad;
  bad.horizon = -1;
  EXPECT_THROW(make_env("lift", bad), std::invalid_argument);
  EnvOptions camera;
  camera.cameras = {"no_such_camera"};
  EXPECT_THROW(make_env("lift", camera), std::invalid_argument);
}

}  // namespace
}  // namespace qwm::envs
