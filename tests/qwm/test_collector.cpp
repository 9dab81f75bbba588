// The training envs in lockstep: episode seeds go out in the order episodes start, only live envs
// are stepped, and wrong inputs are errors.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <map>
#include <stdexcept>

#include "envs/tasks/reach1d.h"
#include "qwm/collector.h"
#include "error_of.h"

namespace qwm {
namespace {

using qwm::test_util::error_of;

// reach1d whose episodes last exactly `length` steps; it records the seed of every reset.
class FixedLengthEnv : public envs::ReachEnv {
 public:
  FixedLengthEnv(int length, std::vector<uint64_t>* seeds) : length_(length), seeds_(seeds) {}
  envs::Observation reset(uint64_t seed) override {
    seeds_->push_back(seed);
    steps_ = 0;
    return envs::ReachEnv::reset(seed);
  }
  envs::StepResult step(const std::vector<double>& action) override {
    auto result = envs::ReachEnv::step(action);
    result.terminated = false;
    result.truncated = ++steps_ >= length_;
    return result;
  }

 private:
  int length_, steps_ = 0;
  std::vector<uint64_t>* seeds_;
};

TEST(Collector, SeedsFollowTheOrderEpisodesStartIn) {
  std::map<int, std::vector<uint64_t>> seeds;  // per env
  int made = 0;
  // env 0's episodes last 2 steps, env 1's last 3.
  Collector collector([&] { const int i = made++; return std::make_unique<FixedLengthEnv>(i + 2, &seeds[i]); }, 2, {},
                      100, 0);
  EXPECT_EQ(collector.state_dim(), 2);
  EXPECT_EQ(collector.action_dim(), 1);
  seeds[0].clear();  // the constructor's reset(0), only for the dimensions
  std::vector<int> stepped;  // which env each step came from, in order
  for (int t = 0; t < 4; ++t) {
    collector.start_idle_envs();
    const auto states = collector.live_states();
    EXPECT_EQ(states.size(0), collector.live_envs());
    for (const auto& step : collector.step(torch::zeros({states.size(0), 1}))) stepped.push_back(step.env);
  }
  // t1: episodes 0 (env 0), 1 (env 1); env 0 ends at t2 and starts episode 2; env 1 ends at t3 and
  // starts 3; env 0 ends again at t4.
  EXPECT_EQ(seeds[0], (std::vector<uint64_t>{100, 102}));
  EXPECT_EQ(seeds[1], (std::vector<uint64_t>{101, 103}));
  EXPECT_EQ(stepped, (std::vector<int>{0, 1, 0, 1, 0, 1, 0, 1}));
  EXPECT_EQ(collector.episodes_started(), 4);
  EXPECT_EQ(collector.live_envs(), 1);  // env 0 just ended; env 1 is one step into episode 3
}

TEST(Collector, AnEndedEnvWaitsForTheNextStart) {
  std::vector<uint64_t> seeds;
  Collector collector([&] { return std::make_unique<FixedLengthEnv>(1, &seeds); }, 3, {}, 0, 7);
  collector.start_idle_envs();
  const auto steps = collector.step(torch::zeros({3, 1}));
  ASSERT_EQ(steps.size(), 3u);
  for (const auto& step : steps) {
    EXPECT_TRUE(step.episode_over());
    EXPECT_EQ(step.state.size(), 2u);
    EXPECT_EQ(step.next_state.size(), 2u);
  }
  EXPECT_EQ(collector.live_envs(), 0);
  EXPECT_EQ(collector.live_states().size(0), 0);
  collector.restart_seeds_at(20);
  collector.start_idle_envs();
  EXPECT_EQ(seeds.back(), 22u);
}

TEST(Collector, BadInputIsAnError) {
  std::vector<uint64_t> seeds;
  auto make = [&] { return std::make_unique<FixedLengthEnv>(5, &seeds); };
  EXPECT_NE(error_of([&] { Collector(make, 0, {}, 0, 0); }).find("num_envs"), std::string::npos);
  Collector collector(make, 2, {}, 0, 0);
  collector.start_idle_envs();
  EXPECT_NE(error_of([&] { collector.step(torch::zeros({1, 1})); }).find("[2, 1]"), std::string::npos);
  EXPECT_THROW(collector.restart_seeds_at(0), std::logic_error);
}

}  // namespace
}  // namespace qwm
