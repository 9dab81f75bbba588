// The five pixel tasks: LIBERO's keys, instructions and cameras; their goal predicates on
// hand-built success and failure states; seeded resets that start at rest; the scripted experts.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "envs/env.h"
#include "envs/experts/expert.h"
#include "envs/pixel_tasks.h"
#include "envs/tasks/libero_language.h"
#include "envs/tasks/libero_objects.h"
#include "test_env_strict.h"

namespace qwm::envs {
namespace {

using testing::MujocoStrictTest;

const char* const kPixelTasks[] = {"libero_2", "libero_28", "libero_29", "libero_60", "libero_79"};

int body_id(const Env& env, const std::string& name) { return require_id(env.model(), mjOBJ_BODY, name); }

double* free_qpos(Env& env, const std::string& body) {
  const mjModel* m = env.model();
  return env.data()->qpos + m->jnt_qposadr[m->body_jntadr[body_id(env, body)]];
}

// Puts a free body at `local` in the frame of `frame_body` (upright, turned like that body), then
// recomputes kinematics and contacts.
void place_in_frame(Env& env, const std::string& body, const std::string& frame_body, std::array<double, 3> local) {
  const mjData* d = env.data();
  const int f = body_id(env, frame_body);
  const double* R = d->xmat + 9 * f;
  double* q = free_qpos(env, body);
  for (int k = 0; k < 3; ++k) {
    q[k] = d->xpos[3 * f + k] + R[3 * k] * local[0] + R[3 * k + 1] * local[1] + R[3 * k + 2] * local[2];
  }
  const double yaw = std::atan2(R[3], R[0]);
  q[3] = std::cos(yaw / 2), q[4] = 0, q[5] = 0, q[6] = std::sin(yaw / 2);
  mj_forward(env.model(), env.data());
}

void set_joint(Env& env, const std::string& joint, double value) {
  const mjModel* m = env.model();
  env.data()->qpos[m->jnt_qposadr[require_id(m, mjOBJ_JOINT, joint)]] = value;
  mj_forward(m, env.data());
}

class PixelTaskTest : public MujocoStrictTest, public ::testing::WithParamInterface<const char*> {};

TEST_P(PixelTaskTest, LiberoKeysInstructionAndCameras) {
  EnvOptions options;
  auto probe = make_env(GetParam());
  options.cameras = probe->pixel_cameras();
  options.image_width = options.image_height = 64;
  auto env = make_env(GetParam(), options);
  EXPECT_EQ(env->horizon(), 600);
  const Observation obs = env->reset(1);
  const std::vector<std::pair<std::string, size_t>> keys = {
      {"ee_pos", 3}, {"ee_ori", 3}, {"ee_states", 6}, {"gripper_states", 2}, {"joint_states", 7}};
  ASSERT_EQ(obs.low_dim.size(), keys.size());
  for (size_t i = 0; i < keys.size(); ++i) {
    EXPECT_EQ(obs.low_dim[i].first, keys[i].first);
    EXPECT_EQ(obs.low_dim[i].second.size(), keys[i].second);
  }
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(obs.at("ee_states")[k], obs.at("ee_pos")[k]);
    EXPECT_EQ(obs.at("ee_states")[3 + k], obs.at("ee_ori")[k]);
  }
  ASSERT_EQ(obs.images.size(), 2u);
  EXPECT_EQ(obs.images[0].first, "agentview_rgb");
  EXPECT_EQ(obs.images[1].first, "eye_in_hand_rgb");
  EXPECT_EQ(obs.image("agentview_rgb").width, 64);
  EXPECT_EQ(obs.instruction, pixel_task_info(GetParam()).instruction);
  EXPECT_EQ(obs.instruction_tokens, tasks::tokenize_instruction(obs.instruction));
  EXPECT_FALSE(env->success());
}

TEST_P(PixelTaskTest, SeededResetsStartAtRest) {
  // 40 seeds per task, 200 over the five: every free object (and the drawer) stays put while
  // the robot holds still for 10 steps.
  auto env = make_env(GetParam());
  const mjModel* m = env->model();
  for (uint64_t seed = 0; seed < 40; ++seed) {
    env->reset(seed);
    std::vector<double> before(env->data()->qpos, env->data()->qpos + m->nq);
    for (int t = 0; t < 10; ++t) env->step({0, 0, 0, 0, 0, 0, -1});
    for (int j = 0; j < m->njnt; ++j) {
      const std::string name = mj_id2name(m, mjOBJ_JOINT, j);
      if (name.rfind("robot0_", 0) == 0 || name.rfind("gripper0_", 0) == 0) continue;
      const int adr = m->jnt_qposadr[j];
      const int n = m->jnt_type[j] == mjJNT_FREE ? 3 : 1;  // positions of free bodies, slides
      for (int k = 0; k < n; ++k) {
        EXPECT_NEAR(env->data()->qpos[adr + k], before[adr + k], 0.003) << GetParam() << " seed " << seed << " " << name;
      }
    }
    EXPECT_FALSE(env->success()) << GetParam() << " seed " << seed;
  }
}

TEST_P(PixelTaskTest, ExpertSucceedsOnAFixedSeed) {
  auto env = make_env(GetParam());
  auto expert = make_expert(GetParam(), "ph", 3);
  const ExpertEpisode episode = run_expert_episode(*env, *expert, 3);
  EXPECT_TRUE(episode.success) << GetParam() << " ended in phase " << episode.final_phase << " after "
                               << episode.length << " steps";
}

INSTANTIATE_TEST_SUITE_P(Libero, PixelTaskTest, ::testing::ValuesIn(kPixelTasks));

class PixelGoalTest : public MujocoStrictTest {};

TEST_F(PixelGoalTest, BowlRestingInTheDrawerCountsButOnItsEdgeDoesNot) {
  for (const char* task : {"libero_2", "libero_29"}) {
    auto env = make_env(task);
    env->reset(0);
    const std::string cabinet = std::string(task) == "libero_2" ? "wooden_cabinet_1" : "white_cabinet_1";
    const std::string drawer = cabinet + "_top_drawer";
    place_in_frame(*env, "akita_black_bowl_1", drawer, {-0.02, 0, 0.0075});  // on the floor, inside
    EXPECT_TRUE(env->success()) << task;
    place_in_frame(*env, "akita_black_bowl_1", drawer, {tasks::kDrawerFrontX + 0.006, 0, 0.0695});  // on the front's edge
    EXPECT_FALSE(env->success()) << task;
    place_in_frame(*env, "akita_black_bowl_1", drawer, {-0.02, 0, 0.03});  // inside but floating: no contact
    EXPECT_FALSE(env->success()) << task;
  }
}

TEST_F(PixelGoalTest, DrawerShutCountsButThreeCentimetresOpenDoesNot) {
  auto env = make_env("libero_28");
  env->reset(0);
  EXPECT_FALSE(env->success());  // starts open
  set_joint(*env, "white_cabinet_1_top_drawer_joint", 0.03);
  EXPECT_FALSE(env->success());
  set_joint(*env, "white_cabinet_1_top_drawer_joint", 0.002);
  EXPECT_TRUE(env->success());
}

TEST_F(PixelGoalTest, LeftBowlInTheTrayCountsButTheRightOneOrTheRimDoesNot) {
  auto env = make_env("libero_60");
  env->reset(0);
  place_in_frame(*env, "akita_black_bowl_1", "wooden_tray_1", {0, 0, 0.0115});
  EXPECT_TRUE(env->success());
  place_in_frame(*env, "akita_black_bowl_1", "wooden_tray_1", {0.116, 0, 0.0305});  // on the rim
  EXPECT_FALSE(env->success());
  env->reset(0);
  place_in_frame(*env, "akita_black_bowl_2", "wooden_tray_1", {0, 0, 0.0115});  // the other bowl
  EXPECT_FALSE(env->success());
}

TEST_F(PixelGoalTest, BookInTheLeftCompartmentCountsButNotInTheRightOne) {
  auto env = make_env("libero_79");
  env->reset(0);
  const double y = (tasks::kCaddyLeftLow[1] + tasks::kCaddyLeftHigh[1]) / 2;
  place_in_frame(*env, "black_book_1", "desk_caddy_1", {0, y, 0.0075});
  EXPECT_TRUE(env->success());
  // The caddy is turned by pi: its left compartment is on the camera's left (world -y).
  EXPECT_LT(env->body_pos("black_book_1")[1], env->body_pos("desk_caddy_1")[1]);
  place_in_frame(*env, "black_book_1", "desk_caddy_1", {0, -y, 0.0075});
  EXPECT_FALSE(env->success());
}

TEST(PixelTaskInfo, InstructionsTokenizeAndUnknownNamesAreClearErrors) {
  const auto names = env_names();
  for (const char* task : kPixelTasks) EXPECT_NE(std::find(names.begin(), names.end(), task), names.end()) << task;
  for (const auto& info : pixel_tasks()) {
    const auto ids = tasks::tokenize_instruction(info.instruction);
    ASSERT_EQ(ids.size(), static_cast<size_t>(tasks::kInstructionTokens));
    EXPECT_GT(ids[0], 0);
    for (int64_t id : ids) EXPECT_LE(id, static_cast<int64_t>(tasks::instruction_vocabulary().size()));
  }
  EXPECT_EQ(pixel_task_info("libero_28").env_name(), "KITCHEN_SCENE5_close_the_top_drawer_of_the_cabinet");
  EXPECT_THROW(pixel_task_info("lift"), std::invalid_argument);
  EXPECT_THROW(tasks::tokenize_instruction("open the fridge"), std::invalid_argument);
  EXPECT_THROW(make_env("libero_3"), std::invalid_argument);
}

}  // namespace
}  // namespace qwm::envs
