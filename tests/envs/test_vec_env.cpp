// VecEnv: batched, threaded stepping gives exactly what stepping the envs one by one gives.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "envs/env.h"
#include "envs/task_env.h"
#include "envs/vec_env.h"
#include "test_env_strict.h"

namespace qwm::envs {
namespace {

using testing::MujocoStrictTest;

class VecEnvTest : public MujocoStrictTest {};

TEST_F(VecEnvTest, MatchesSequentialStepsWithAutoReset) {
  const int n = 3, steps = 6;
  VecEnvOptions options;
  options.env.horizon = 4;  // forces one auto-reset per env inside the run
  options.num_threads = 2;
  VecEnv vec("square", n, options);
  ASSERT_EQ(vec.obs_dim(), 23);
  torch::Tensor obs = vec.reset(100);
  ASSERT_EQ(obs.sizes(), (std::vector<int64_t>{n, 23}));
  ASSERT_EQ(obs.scalar_type(), torch::kFloat32);

  std::vector<std::unique_ptr<Env>> reference;
  for (int i = 0; i < n; ++i) {
    reference.push_back(make_env("square", options.env));
    auto first = reference[i]->reset(100 + i).flat();
    for (int k = 0; k < 23; ++k) EXPECT_EQ(obs[i][k].item<float>(), static_cast<float>(first[k]));
  }
  torch::manual_seed(0);
  for (int t = 0; t < steps; ++t) {
    torch::Tensor actions = torch::rand({n, 7}, torch::kFloat64) * 2 - 1;
    VecStep result = vec.step(actions);
    for (int i = 0; i < n; ++i) {
      std::vector<double> action(actions[i].data_ptr<double>(), actions[i].data_ptr<double>() + 7);
      StepResult expected = reference[i]->step(action);
      auto final_obs = expected.obs.flat();
      EXPECT_EQ(result.truncated[i].item<bool>(), expected.truncated);
      EXPECT_EQ(result.terminated[i].item<bool>(), expected.terminated);
      EXPECT_EQ(result.reward[i].item<float>(), static_cast<float>(expected.reward));
      std::vector<double> next = final_obs;
      if (expected.truncated || expected.terminated) {
        next = reference[i]->reset(100 + i + n).flat();  // the env's second episode
      }
      for (int k = 0; k < 23; ++k) {
        ASSERT_EQ(result.final_obs[i][k].item<float>(), static_cast<float>(final_obs[k])) << "t " << t << " env " << i;
        ASSERT_EQ(result.obs[i][k].item<float>(), static_cast<float>(next[k])) << "t " << t << " env " << i;
      }
    }
  }
}

TEST_F(VecEnvTest, ErrorsAreClear) {
  VecEnvOptions options;
  options.auto_reset = false;
  options.env.horizon = 1;
  options.num_threads = 2;
  VecEnv vec("lift", 2, options);
  vec.reset(0);
  EXPECT_THROW(vec.step(torch::zeros({3, 7})), std::invalid_argument);
  auto result = vec.step(torch::zeros({2, 7}));
  EXPECT_TRUE(result.truncated.all().item<bool>());
  // Without auto-reset a finished env may not be stepped again: the worker's error reaches us.
  EXPECT_THROW(vec.step(torch::zeros({2, 7})), std::logic_error);
  EXPECT_THROW(VecEnv("lift", 0), std::invalid_argument);
  EXPECT_THROW(VecEnv("nope", 1), std::invalid_argument);
}

TEST_F(VecEnvTest, TasksShareOneModel) {
  VecEnv vec("can", 2);
  EXPECT_EQ(vec.env(0).model(), vec.env(1).model());
  EXPECT_NE(vec.env(0).data(), vec.env(1).data());
}

}  // namespace
}  // namespace qwm::envs
