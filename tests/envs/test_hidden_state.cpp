// Env::get_hidden_state: what step() depends on beyond Robomimic's [time, qpos, qvel]. An env
// restored with set_state and set_hidden_state takes exactly the step the env it was read from
// takes; with set_state alone the gripper's command, the nullspace pose, the solver's warm start
// and Lift's cube size are lost (the simulator world model, docs/search.md "Bounds").
#include <gtest/gtest.h>
#include <fmt/format.h>
#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "envs/env.h"
#include "envs/experts/expert.h"

namespace qwm::envs {
namespace {

double max_gap(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return std::numeric_limits<double>::infinity();
  double gap = 0;
  for (size_t i = 0; i < a.size(); ++i) gap = std::max(gap, std::abs(a[i] - b[i]));
  return gap;
}

// An expert episode on `task`. Before every step a twin env, reset to another episode (another
// cube size, nullspace pose and gripper command), is restored from the live env; both take the
// expert's action.
struct TwinGap {
  double obs = 0, state = 0;  // the largest |live - twin| after a step
  int steps = 0;
  bool success = false;
};
TwinGap twin_gap(const std::string& task, uint64_t seed, bool with_hidden_state) {
  auto env = make_env(task), twin = make_env(task);
  auto expert = make_expert(task, "ph", seed);
  auto obs = env->reset(seed);
  TwinGap gap;
  for (;;) {
    const auto action = expert->act(obs, *env);
    twin->reset(seed + 1000);
    twin->set_state(env->get_state());
    if (with_hidden_state) twin->set_hidden_state(env->get_hidden_state());
    const auto live = env->step(action);
    const auto copy = twin->step(action);
    gap.obs = std::max(gap.obs, max_gap(live.obs.flat(), copy.obs.flat()));
    gap.state = std::max(gap.state, max_gap(env->get_state(), twin->get_state()));
    ++gap.steps;
    obs = live.obs;
    if (live.terminated || live.truncated) {
      gap.success = live.success;
      return gap;
    }
  }
}

TEST(HiddenState, ARestoredTwinTakesExactlyTheLiveEnvsStepOnLift) {
  const auto gap = twin_gap("lift", 3, /*with_hidden_state=*/true);
  EXPECT_TRUE(gap.success) << "the expert episode should lift the cube (a grasp is what this tests)";
  EXPECT_EQ(gap.obs, 0.0) << "over " << gap.steps << " steps";
  EXPECT_EQ(gap.state, 0.0) << "over " << gap.steps << " steps";
}

TEST(HiddenState, ARestoredTwinTakesExactlyTheLiveEnvsStepOnCan) {
  const auto gap = twin_gap("can", 5, /*with_hidden_state=*/true);
  EXPECT_TRUE(gap.success);
  EXPECT_EQ(gap.obs, 0.0) << "over " << gap.steps << " steps";
  EXPECT_EQ(gap.state, 0.0) << "over " << gap.steps << " steps";
}

// A LIBERO kitchen scene places its cabinet per episode: the hidden state carries where.
TEST(HiddenState, ARestoredTwinTakesExactlyTheLiveEnvsStepOnAKitchenScene) {
  const auto gap = twin_gap("libero_28", 2, /*with_hidden_state=*/true);
  EXPECT_TRUE(gap.success);
  EXPECT_EQ(gap.obs, 0.0) << "over " << gap.steps << " steps";
  EXPECT_EQ(gap.state, 0.0) << "over " << gap.steps << " steps";
}

TEST(HiddenState, WithoutItTheTwinsStepIsNotTheLiveEnvs) {
  const auto gap = twin_gap("lift", 3, /*with_hidden_state=*/false);
  // Mostly the gripper's command (docs/search.md "Bounds" has the measurement).
  EXPECT_GT(gap.obs, 3e-3) << "set_state alone loses the gripper's command, the nullspace pose and the cube size";
}

TEST(HiddenState, ItsLayoutIsCheckedAndAnEnvWithoutOneHasNone) {
  auto lift = make_env("lift");
  lift->reset(1);
  const auto hidden = lift->get_hidden_state();
  const int nv = lift->model()->nv;
  // gripper state, 7 nullspace angles, the warm start (nv), the cube's half size
  ASSERT_EQ(hidden.size(), static_cast<size_t>(1 + 7 + nv + 1));
  EXPECT_GE(hidden.back(), 0.020);
  EXPECT_LE(hidden.back(), 0.022);
  try {
    lift->set_hidden_state({1.0, 2.0});
    ADD_FAILURE() << "a short hidden state was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(fmt::format("needs {} values", hidden.size())), std::string::npos) << e.what();
  }
  auto bad = hidden;
  bad[0] = std::nan("");
  EXPECT_THROW(lift->set_hidden_state(bad), std::invalid_argument);
  EXPECT_NO_THROW(lift->set_hidden_state(hidden));

  auto reach = make_env("reach1d");
  reach->reset(1);
  EXPECT_TRUE(reach->get_hidden_state().empty());
  EXPECT_NO_THROW(reach->set_hidden_state({}));
  EXPECT_THROW(reach->set_hidden_state({1.0}), std::invalid_argument);
}

}  // namespace
}  // namespace qwm::envs
