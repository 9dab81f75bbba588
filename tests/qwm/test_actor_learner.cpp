// Online training as one learner and several actor processes (qwm/actor_learner.h), here as threads
// of one process over loopback: every transition an actor sends is stored by the learner exactly
// once, the run learns the reach toy, and its counters add up.
#include <gtest/gtest.h>
#include <fmt/format.h>

#include <algorithm>
#include <map>
#include <tuple>

#include "on_ranks.h"
#include "qwm/reach_demos.h"
#include "qwm/run_config.h"
#include "reach_toy_config.h"
#include "qwm/trainer.h"


namespace qwm {
namespace {

RunConfig toy_config(const std::string& name) { return reach_toy_config(name, "qwm_actor_learner_runs"); }

// A transition as a sortable key (obs, action, next obs, reward, terminated).
using Key = std::tuple<std::vector<float>, std::vector<float>, std::vector<float>, float, bool>;
Key key_of(const Transition& t) { return {t.obs, t.action, t.next_obs, static_cast<float>(t.reward), t.terminated}; }

struct RankResult {
  TrainSummary summary;
  std::vector<Key> transitions;  // what it sent (actor) or stored (learner)
  std::string error;
  int64_t replay_insertions = -1;
};

// train(config) on `world_size` ranks, one thread each.
std::vector<RankResult> train_on_ranks(const RunConfig& config, int world_size, int64_t demo_episodes = 5) {
  std::vector<RankResult> results(static_cast<size_t>(world_size));
  const auto errors = on_ranks(world_size, [&](ProcessGroup& group) {
    auto& result = results[static_cast<size_t>(group.rank())];
    TrainOptions options;
    options.group = &group;
    if (group.rank() == 0) options.demos = reach_expert_demos(demo_episodes, 100).transitions;
    options.on_env_step = [&result](const Transition& t) { result.transitions.push_back(key_of(t)); };
    options.on_finish = [&result](const ReplayBuffer& replay) { result.replay_insertions = replay.online().insertions(); };
    result.summary = train(config, options);
  });
  for (size_t r = 0; r < results.size(); ++r) results[r].error = errors[r];
  return results;
}

TEST(ActorLearner, EveryTransitionAnActorSentIsStoredExactlyOnce) {
  auto config = toy_config("exactly_once");
  config.train.num_envs = 2;
  config.train.env_steps = 400;
  config.train.start_steps = 50;
  config.train.checkpoint_every = 150;  // two drains mid-run, then the end
  config.train.actor_sync_every = 3;    // rounds with and without weights
  config.train.eval_every = 0;
  config.train.eval_episodes = 2;
  const auto results = train_on_ranks(config, 3);
  for (const auto& r : results) ASSERT_EQ(r.error, "");

  const auto& learner = results[0];
  std::vector<Key> sent;
  int64_t produced = 0;
  for (int rank = 1; rank < 3; ++rank) {
    const auto& actor = results[static_cast<size_t>(rank)];
    EXPECT_GT(actor.summary.env_steps, 100) << "rank " << rank << " did not share the work";
    produced += actor.summary.env_steps;
    sent.insert(sent.end(), actor.transitions.begin(), actor.transitions.end());
  }
  EXPECT_EQ(learner.summary.env_steps, produced);
  EXPECT_EQ(static_cast<int64_t>(learner.transitions.size()), produced);
  EXPECT_EQ(learner.replay_insertions, produced);
  EXPECT_GE(produced, config.train.env_steps);
  auto stored = learner.transitions;
  std::sort(sent.begin(), sent.end());
  std::sort(stored.begin(), stored.end());
  EXPECT_TRUE(sent == stored) << "the learner's transitions are not the actors' ones, each once";
  EXPECT_EQ(std::adjacent_find(stored.begin(), stored.end()), stored.end()) << "a transition was stored twice";
  // UTD counted per env step, as in one process.
  EXPECT_EQ(learner.summary.updates, (learner.summary.env_steps - config.train.start_steps + 1) * config.train.utd);
}

// The actors act one round behind the learner, as train.overlap does in one process; the toy is
// learnt in the same 4,000 env steps that test needs, from the 20 demos the one-process test uses
// (with 5, the threads' arrival order decided it: one CI run ended at 0.67; with 20, eight runs
// two at a time all ended at 0.87).
TEST(ActorLearner, TwoActorsLearnTheReachToy) {
  auto config = toy_config("learns");
  config.train.num_envs = 2;
  config.train.env_steps = 4000;
  config.train.eval_every = 4000;
  const auto results = train_on_ranks(config, 3, 20);
  for (const auto& r : results) ASSERT_EQ(r.error, "");
  ASSERT_TRUE(results[0].summary.last_eval.has_value());
  EXPECT_GE(results[0].summary.last_eval->success_rate, 0.7);
}

TEST(ActorLearner, OverlapIsForOneProcess) {
  auto config = toy_config("overlap");
  config.train.overlap = true;
  const auto results = train_on_ranks(config, 2);
  EXPECT_NE(results[0].error.find("train.overlap is for one process"), std::string::npos) << results[0].error;
}

}  // namespace
}  // namespace qwm
