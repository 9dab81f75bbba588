// The tool_hang ph expert on one real episode (about a second): both stages, in order.
#include <gtest/gtest.h>

#include <cmath>

#include "envs/env.h"
#include "envs/experts/expert.h"

TEST(ExpertToolHang, ProficientInsertsTheFrameThenHangsTheTool) {
  const uint64_t seed = 1;
  auto env = qwm::envs::make_env("tool_hang");
  auto expert = qwm::envs::make_expert("tool_hang", "ph", seed);
  int first_assembled = -1, first_hung = -1, step = 0;
  bool actions_in_range = true;
  const auto episode = qwm::envs::run_expert_episode(
      *env, *expert, seed,
      [&](const qwm::envs::Observation&, const std::vector<double>& action, const qwm::envs::StepResult& result) {
        for (double a : action) actions_in_range = actions_in_range && std::isfinite(a) && std::abs(a) <= 1.0;
        const auto object = result.obs.at("object");  // [42] frame_is_assembled, [43] tool_on_frame
        if (object[42] == 1.0 && first_assembled < 0) first_assembled = step;
        if (object[43] == 1.0 && first_hung < 0) first_hung = step;
        ++step;
      });
  EXPECT_TRUE(episode.success) << "ended in phase " << episode.final_phase << " after " << episode.length << " steps";
  EXPECT_FALSE(episode.unstable);
  EXPECT_EQ(episode.retries, 0);
  EXPECT_TRUE(actions_in_range);
  EXPECT_LT(episode.length, 600) << "leave the 700-step horizon some room";
  // The frame goes in first and stays in; the tool is hung afterwards (and only then success).
  ASSERT_GE(first_assembled, 0);
  ASSERT_GE(first_hung, 0);
  EXPECT_LT(first_assembled + 100, first_hung);
  EXPECT_EQ(first_hung + 1, episode.length);
}
