// qwm soak's counting (envs/soak.h): on the reach toy every count is known by hand, a fault env
// shows that instabilities and NaN observations are counted, and workers do not change the report.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>

#include "envs/soak.h"
#include "envs/tasks/reach1d.h"

namespace qwm::envs {
namespace {

// The reach toy, but every third episode (by reset seed) goes unstable at its second step and
// every fifth puts NaN into its first observation.
class FaultyReach : public ReachEnv {
 public:
  FaultyReach() : ReachEnv(10) {}
  Observation reset(uint64_t seed) override {
    seed_ = seed;
    step_ = 0;
    return ReachEnv::reset(seed);
  }
  StepResult step(const std::vector<double>& action) override {
    StepResult result = ReachEnv::step(action);
    ++step_;
    if (seed_ % 5 == 0 && step_ == 1) result.obs.low_dim[0].second[0] = std::numeric_limits<double>::quiet_NaN();
    if (seed_ % 3 == 0 && step_ == 2 && !result.terminated) {
      result.unstable = true;
      result.truncated = true;
    }
    return result;
  }

 private:
  uint64_t seed_ = 0;
  int step_ = 0;
};

TEST(Soak, CountsEveryEpisodeAndStepOfTheReachToy) {
  SoakOptions options;
  options.episodes = 40;
  const auto report = soak([] { return std::make_unique<ReachEnv>(10); }, options);
  EXPECT_EQ(report.task, "reach1d");
  EXPECT_EQ(report.episodes, 40);
  EXPECT_EQ(report.successes + report.truncations, 40);  // each episode ends one way or the other
  EXPECT_GE(report.steps, 40);
  EXPECT_LE(report.steps, 40 * 10);
  EXPECT_EQ(report.instabilities, 0);
  EXPECT_EQ(report.nonfinite_observations, 0);
  EXPECT_EQ(report.first_unstable_episode, -1);
}

TEST(Soak, CountsInstabilitiesAndNonFiniteObservations) {
  SoakOptions options;
  options.episodes = 30;
  options.seed = 1;  // episodes 0..29 reset with seeds 1..30
  const auto report = soak([] { return std::make_unique<FaultyReach>(); }, options);
  // Seeds divisible by 5: 5, 10, ..., 30 = 6 episodes with a NaN observation (each at step 1,
  // which every episode reaches). Seeds divisible by 3 that are still running at step 2 go unstable.
  EXPECT_EQ(report.nonfinite_observations, 6);
  EXPECT_GT(report.instabilities, 0);
  EXPECT_LE(report.instabilities, 10);  // seeds 3, 6, ..., 30
  EXPECT_EQ(report.first_unstable_episode % 3, 2);  // episode e has seed e + 1
}

TEST(Soak, TheReportDoesNotDependOnTheNumberOfWorkers) {
  SoakOptions options;
  options.episodes = 25;
  options.seed = 7;
  const auto one = soak([] { return std::make_unique<FaultyReach>(); }, options);
  options.workers = 3;
  const auto three = soak([] { return std::make_unique<FaultyReach>(); }, options);
  EXPECT_EQ(one.steps, three.steps);
  EXPECT_EQ(one.successes, three.successes);
  EXPECT_EQ(one.instabilities, three.instabilities);
  EXPECT_EQ(one.nonfinite_observations, three.nonfinite_observations);
  EXPECT_EQ(one.first_unstable_episode, three.first_unstable_episode);
}

TEST(Soak, AnExceptionFromAnEnvIsABugAndPropagates) {
  struct Throwing : ReachEnv {
    StepResult step(const std::vector<double>&) override { throw std::logic_error("a bug in the task"); }
  };
  SoakOptions options;
  options.workers = 2;
  EXPECT_THROW(soak([] { return std::make_unique<Throwing>(); }, options), std::logic_error);
}

TEST(Soak, ALiftEpisodeOfRandomActionsStaysFinite) {
  SoakOptions options;
  options.episodes = 2;
  EnvOptions env_options;
  env_options.horizon = 50;
  const auto report = soak([&] { return make_env("lift", env_options); }, options);
  EXPECT_EQ(report.task, "lift");
  EXPECT_EQ(report.steps, 100);
  EXPECT_EQ(report.nonfinite_observations, 0);
}

}  // namespace
}  // namespace qwm::envs
