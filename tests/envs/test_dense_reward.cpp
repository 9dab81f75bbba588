// EnvOptions::dense_reward on Lift (docs/envs.md "Dense reward"): robosuite's staged reward worked
// from the observation by hand, success that no longer ends the episode, the same reward from
// recorded states, and the tasks that have none.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

#include "envs/env.h"
#include "envs/experts/expert.h"

namespace qwm::envs {
namespace {

const std::vector<double>& object_of(const Observation& obs) {
  for (const auto& [key, values] : obs.low_dim)
    if (key == "object") return values;
  throw std::logic_error("no object observation");
}

TEST(DenseReward, LiftPaysReachingThenGraspingThenLiftingAndRunsOnPastSuccess) {
  EnvOptions options;
  options.dense_reward = true;
  auto env = make_env("lift", options);
  auto expert = make_expert("lift", "ph", 0);
  Observation obs = env->reset(0);
  const std::string scene = env->model_xml();
  std::vector<double> states, rewards;
  int grasped = 0, lifted = 0, first_success = -1;
  for (int t = 0;; ++t) {
    const auto state = env->get_state();
    states.insert(states.end(), state.begin(), state.end());
    const auto step = env->step(expert->act(obs, *env));
    ASSERT_FALSE(step.unstable);
    EXPECT_FALSE(step.terminated) << "step " << t;  // success is no terminal under the dense reward
    // The observation's gripper_to_cube_pos is the distance the reaching term uses.
    const auto& object = object_of(step.obs);
    const double distance = std::sqrt(object[7] * object[7] + object[8] * object[8] + object[9] * object[9]);
    const double reaching = (1 - std::tanh(10 * distance)) / 2.25;
    if (step.success) {
      EXPECT_DOUBLE_EQ(step.reward, 1.0) << "step " << t;
      ++lifted;
      if (first_success < 0) first_success = t;
    } else if (std::abs(step.reward - reaching) > 1e-9) {
      EXPECT_NEAR(step.reward, reaching + 0.25 / 2.25, 1e-9) << "step " << t;  // both fingers on the cube
      ++grasped;
    }
    rewards.push_back(step.reward);
    obs = step.obs;
    if (step.truncated) break;
  }
  EXPECT_EQ(env->steps_taken(), env->horizon());  // the episode ran to its horizon
  EXPECT_GT(grasped, 0);
  EXPECT_GT(first_success, 0);
  EXPECT_GT(lifted, 1);  // the cube stays up after the first success, and keeps paying 1

  // The same rewards from the recorded states: the state before step t + 1 is where step t arrived.
  const std::size_t width = env->get_state().size(), steps = rewards.size();
  const auto relabelled = dense_rewards_of_states("lift", scene, states.data() + width, steps - 1, width);
  ASSERT_EQ(relabelled.size(), steps - 1);
  for (std::size_t t = 0; t + 1 < steps; ++t) EXPECT_NEAR(relabelled[t], rewards[t], 1e-9) << "step " << t;
  EXPECT_THROW(dense_rewards_of_states("lift", scene, states.data(), 1, width - 1), std::invalid_argument);
}

TEST(DenseReward, OnlyTheTasksThatDefineOne) {
  EXPECT_EQ(dense_reward_tasks(), std::vector<std::string>{"lift"});
  EnvOptions options;
  options.dense_reward = true;
  for (const char* task : {"can", "square", "tool_hang", "reach1d"}) {
    try {
      make_env(task, options);
      ADD_FAILURE() << task << " built with a dense reward";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(task), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("lift"), std::string::npos) << e.what();
    }
  }
  // The sparse reward is unchanged: 0 before success, and success would end the episode.
  auto env = make_env("lift");
  env->reset(0);
  const auto step = env->step(std::vector<double>(7, 0.0));
  EXPECT_EQ(step.reward, 0.0);
  EXPECT_FALSE(step.terminated);
}

}  // namespace
}  // namespace qwm::envs
