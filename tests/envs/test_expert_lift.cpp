// The lift expert on real episodes (a few seconds), and make_expert's argument checks.
#include <gtest/gtest.h>

#include <cmath>

#include "envs/env.h"
#include "envs/experts/expert.h"

using qwm::envs::ExpertEpisode;

namespace {

struct Trace {
  ExpertEpisode episode;
  std::vector<std::vector<double>> actions;
};

Trace run(const std::string& quality, uint64_t seed) {
  auto env = qwm::envs::make_env("lift");
  auto expert = qwm::envs::make_expert("lift", quality, seed);
  Trace trace;
  trace.episode = qwm::envs::run_expert_episode(
      *env, *expert, seed, [&](const qwm::envs::Observation&, const std::vector<double>& action,
                               const qwm::envs::StepResult&) { trace.actions.push_back(action); });
  return trace;
}

}  // namespace

TEST(ExpertLift, ProficientSucceedsOnFixedSeeds) {
  for (uint64_t seed : {0u, 1u, 2u}) {
    const Trace trace = run("ph", seed);
    EXPECT_TRUE(trace.episode.success) << "seed " << seed << " ended in phase " << trace.episode.final_phase
                                       << " after " << trace.episode.length << " steps";
    EXPECT_EQ(trace.episode.tag, "ph");
    EXPECT_EQ(trace.episode.retries, 0) << "seed " << seed;
    EXPECT_LT(trace.episode.length, 150) << "seed " << seed;  // a clean lift is quick
    for (const auto& action : trace.actions) {
      ASSERT_EQ(action.size(), 7u);
      for (double a : action) {
        ASSERT_TRUE(std::isfinite(a));
        ASSERT_LE(std::abs(a), 1.0);
      }
    }
  }
}

TEST(ExpertLift, MixedSkillDiffersFromProficientOnTheSameSeed) {
  // Seeds whose mh draw is each level; the mh episode must be slower and its actions rougher.
  for (uint64_t seed : {3u, 4u}) {
    const Trace ph = run("ph", seed);
    const Trace mh = run("mh", seed);
    const std::string tag = qwm::envs::mh_skill_tag(seed);
    EXPECT_EQ(mh.episode.tag, tag);
    EXPECT_TRUE(tag == "worse" || tag == "okay" || tag == "better") << tag;
    EXPECT_GT(mh.episode.length, ph.episode.length) << "seed " << seed << " (" << tag << ")";
    // Jitter: steps where a translation command reverses sign. The proportional controller of ph
    // converges without reversing (critically damped OSC); mh's correlated noise reverses often.
    auto reversals = [](const Trace& t) {
      int count = 0;
      for (size_t i = 1; i < t.actions.size(); ++i)
        for (int k = 0; k < 3; ++k)
          count += t.actions[i][k] * t.actions[i - 1][k] < 0 && std::abs(t.actions[i][k]) > 0.02 &&
                   std::abs(t.actions[i - 1][k]) > 0.02;
      return count;
    };
    EXPECT_GT(reversals(mh), reversals(ph) + 2) << "seed " << seed << ": mh " << reversals(mh) << " ph " << reversals(ph);
  }
}

TEST(ExpertLift, MixedSkillTagsCoverAllThreeLevels) {
  int worse = 0, okay = 0, better = 0;
  for (uint64_t seed = 0; seed < 60; ++seed) {
    const std::string tag = qwm::envs::mh_skill_tag(seed);
    worse += tag == "worse";
    okay += tag == "okay";
    better += tag == "better";
  }
  EXPECT_EQ(worse + okay + better, 60);
  EXPECT_GT(worse, 8);
  EXPECT_GT(okay, 8);
  EXPECT_GT(better, 8);
}

TEST(ExpertFactory, UnknownTaskOrQualityListsTheValidOnes) {
  try {
    qwm::envs::make_expert("stack", "ph", 0);
    FAIL() << "no error for an unknown task";
  } catch (const std::invalid_argument& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("stack"), std::string::npos) << message;
    for (const char* task : {"lift", "can", "square", "tool_hang"})
      EXPECT_NE(message.find(task), std::string::npos) << message;
  }
  try {
    qwm::envs::make_expert("lift", "expert", 0);
    FAIL() << "no error for an unknown quality";
  } catch (const std::invalid_argument& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("ph"), std::string::npos) << message;
    EXPECT_NE(message.find("mh"), std::string::npos) << message;
  }
  EXPECT_THROW(qwm::envs::evaluate_expert("lift", "ph", 0, 0), std::invalid_argument);
  for (const auto& task : qwm::envs::expert_tasks())
    for (const auto& quality : qwm::envs::expert_qualities())
      EXPECT_NE(qwm::envs::make_expert(task, quality, 1), nullptr) << task << " " << quality;
}
