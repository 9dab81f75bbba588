// The training loop on the reach1d toy: it learns, resume continues the same run, the replay holds
// only real env transitions (search on), and broken checkpoints/configs give clear errors.
#include <gtest/gtest.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <map>

#include "envs/experts/expert.h"
#include "models/checkpoint.h"
#include "qwm/qwm_policy.h"
#include "envs/tasks/reach1d.h"
#include "qwm/reach_demos.h"
#include "qwm/run_config.h"
#include "reach_toy_config.h"
#include "qwm/trainer.h"
#include "error_of.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

RunConfig toy_config(const std::string& name) { return reach_toy_config(name, "qwm_runs"); }

using qwm::test_util::error_of;

// An env that records every transition it really produced.
class RecordingEnv : public envs::ReachEnv {
 public:
  explicit RecordingEnv(std::vector<Transition>* log) : log_(log) {}
  envs::Observation reset(uint64_t seed) override {
    last_ = envs::ReachEnv::reset(seed);
    return last_;
  }
  envs::StepResult step(const std::vector<double>& action) override {
    auto result = envs::ReachEnv::step(action);
    Transition t;
    for (double v : last_.at("state")) t.obs.push_back(float(v));
    t.action = {float(std::clamp(action[0], -1.0, 1.0))};
    for (double v : result.obs.at("state")) t.next_obs.push_back(float(v));
    t.reward = result.reward;
    t.terminated = result.terminated;
    t.truncated = result.truncated;
    log_->push_back(t);
    last_ = result.obs;
    return result;
  }

 private:
  std::vector<Transition>* log_;
  envs::Observation last_;
};

// 20 expert demos of the reach toy as the offline replay.
TrainOptions reach_demo_options() {
  TrainOptions options;
  options.demos = reach_expert_demos(20, 100).transitions;
  return options;
}

// The untrained actor's success rate on the evaluation episodes a run of `config` plays.
double untrained_success(const RunConfig& config) {
  auto agent = make_agent(config, 2, 1);
  auto untrained = make_policy(config, *agent, 2, 1);
  EvalOptions eval;
  eval.episodes = 30;
  return evaluate(*untrained, [] { return make_task_env("reach1d", 30); }, {}, eval).success_rate;
}

// With the entropy backup on, the soft-Q bonus of staying alive beats reaching the goal on this
// toy (Q climbed to 12 and success fell to 0.1): its config turns train.backup_entropy off.
TEST(Training, RlpdLearnsTheReachToy) {
  auto config = toy_config("learns");
  const double before = untrained_success(config);
  const auto summary = train(config, reach_demo_options());
  ASSERT_TRUE(summary.last_eval.has_value());
  EXPECT_GE(summary.last_eval->success_rate, 0.7) << "before training: " << before;
  EXPECT_EQ(summary.updates, (summary.env_steps - config.train.start_steps + 1) * config.train.utd);
}

// The loop's two speed settings: train.num_envs envs in lockstep, and train.overlap (acting beside
// learning). Every combination must resume exactly and count UTD per env step.
struct LoopSetting {
  int64_t num_envs;
  bool overlap;
};
class TrainingLoop : public ::testing::TestWithParam<LoopSetting> {};

TEST_P(TrainingLoop, ResumeGivesTheSameMetricsAsAnUninterruptedRun) {
  const auto setting = GetParam();
  const std::string tag = fmt::format("_e{}_o{}", setting.num_envs, setting.overlap);
  auto whole = toy_config("whole" + tag);
  whole.train.num_envs = setting.num_envs;
  whole.train.overlap = setting.overlap;
  whole.train.env_steps = 300;
  whole.train.start_steps = 50;
  whole.train.eval_every = 100;
  whole.train.eval_episodes = 4;
  whole.train.checkpoint_every = 150;
  whole.train.log_every = 25;
  TrainOptions options;
  options.demos = reach_expert_demos(5, 100).transitions;
  const auto uninterrupted = train(whole, options);
  EXPECT_EQ(uninterrupted.updates, (uninterrupted.env_steps - whole.train.start_steps + 1) * whole.train.utd);

  auto split = whole;
  split.name = "split" + tag;
  fs::remove_all(fs::path(split.runs_dir) / split.name);
  split.train.env_steps = 150;
  const auto first = train(split, options);
  ASSERT_GE(first.env_steps, 150);
  auto resumed = load_run_config_for_resume(first.run_dir, {"train.env_steps=300"});
  resumed.train.progress = false;
  TrainOptions resume = options;
  resume.resume = true;
  const auto second = train(resumed, resume);
  EXPECT_EQ(second.env_steps, uninterrupted.env_steps);
  EXPECT_EQ(second.updates, uninterrupted.updates);

  auto comparable = [](const std::string& dir) {
    std::vector<std::tuple<int64_t, std::string, double>> rows;
    for (const auto& row : read_metrics(dir))
      if (row.metric != "wall_seconds" && row.metric != "updates_per_second" && row.metric != "env_steps_per_second")
        rows.emplace_back(row.env_steps, row.metric, row.value);
    return rows;
  };
  const auto a = comparable(uninterrupted.run_dir);
  const auto b = comparable(first.run_dir);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(std::get<0>(a[i]), std::get<0>(b[i]));
    EXPECT_EQ(std::get<1>(a[i]), std::get<1>(b[i]));
    EXPECT_NEAR(std::get<2>(a[i]), std::get<2>(b[i]), 1e-6) << std::get<1>(a[i]) << " at " << std::get<0>(a[i]);
  }
}

INSTANTIATE_TEST_SUITE_P(Settings, TrainingLoop,
                         ::testing::Values(LoopSetting{1, false}, LoopSetting{3, false}, LoopSetting{1, true},
                                           LoopSetting{3, true}),
                         [](const auto& info) {
                           return fmt::format("envs{}_{}", info.param.num_envs, info.param.overlap ? "overlap" : "serial");
                         });

// The policy one step behind (overlap) on four envs still learns the toy, given 4,000 env steps
// instead of 3,000 (seeds 0 to 3 reached 0.77, 0.83, 0.97 and 0.97; at 3,000 seed 0 was at 0.50,
// where the serial loop had 0.73).
TEST(Training, FourEnvsWithOverlapLearnTheReachToy) {
  auto config = toy_config("learns_overlap");
  config.train.num_envs = 4;
  config.train.overlap = true;
  config.train.env_steps = 4000;
  config.train.eval_every = 4000;
  const double before = untrained_success(config);
  const auto summary = train(config, reach_demo_options());
  ASSERT_TRUE(summary.last_eval.has_value());
  EXPECT_GE(summary.last_eval->success_rate, 0.7) << "before training: " << before;
  EXPECT_GT(summary.last_eval->success_rate, before);
}

struct SearchingRun {
  int64_t num_envs;
  search::PlannerKind planner;
};
class RealTransitions : public ::testing::TestWithParam<SearchingRun> {};

TEST_P(RealTransitions, ReplayHoldsOnlyRealTransitionsWhileSearching) {
  auto config = toy_config(fmt::format("real_only_{}_{}", GetParam().num_envs, search::to_string(GetParam().planner)));
  config.train.num_envs = GetParam().num_envs;
  config.train.env_steps = 120;
  config.train.start_steps = 40;
  config.train.eval_every = 0;
  config.train.eval_episodes = 2;
  // A small (untrained) world model: the search runs, but must never feed the replay.
  models::DynamicsModelOptions wm;
  wm.state_dim = 2;
  wm.action_dim = 1;
  wm.hidden_sizes = {16};
  models::DynamicsModel model(wm);
  const std::string wm_path = ::testing::TempDir() + "qwm_toy_wm.pt";
  models::save_model(model, wm_path);
  config.world_model.path = wm_path;
  config.search.at = SearchAt::Both;
  config.search.params.depth = 2;
  config.search.params.n = 4;
  config.search.params.k = 2;
  config.search.params.n_leaf = 2;
  config.search.planner = GetParam().planner;
  config.search.mppi.horizon = 2, config.search.mppi.iterations = 2, config.search.mppi.samples = 16;
  config.search.mppi.policy_samples = 2, config.search.mppi.elites = 4;

  std::vector<Transition> real;
  TrainOptions options;
  options.make_env = [&real] { return std::make_unique<RecordingEnv>(&real); };
  int64_t callbacks = 0;
  options.on_env_step = [&](const Transition&) { ++callbacks; };
  Batch contents;
  int64_t insertions = 0;
  options.on_finish = [&](const ReplayBuffer& replay) {
    contents = replay.online().contents();
    insertions = replay.online().insertions();
  };
  // Evaluation envs record too: keep only the training env's log by counting env steps.
  const auto summary = train(config, options);
  EXPECT_EQ(insertions, summary.env_steps);
  EXPECT_EQ(callbacks, summary.env_steps);
  ASSERT_EQ(contents.size(), summary.env_steps);
  // The training env was made first; evaluation envs log after training ended.
  ASSERT_GE(static_cast<int64_t>(real.size()), summary.env_steps);
  bool saw_truncation = false;
  for (int64_t i = 0; i < summary.env_steps; ++i) {
    const auto& t = real[static_cast<size_t>(i)];
    EXPECT_FLOAT_EQ(contents.obs[i][0].item<float>(), t.obs[0]);
    EXPECT_FLOAT_EQ(contents.next_obs[i][0].item<float>(), t.next_obs[0]);
    EXPECT_NEAR(contents.actions[i][0].item<float>(), t.action[0], 1e-6);
    EXPECT_FLOAT_EQ(contents.rewards[i].item<float>(), float(t.reward));
    // Terminal only on success; a truncated step is stored as non-terminal (bootstraps).
    EXPECT_EQ(contents.terminals[i].item<float>() > 0.5f, t.terminated);
    saw_truncation |= t.truncated;
  }
  EXPECT_TRUE(saw_truncation) << "the run never hit the horizon: the truncation row went untested";
}

// The training envs step in env order, so with several envs the log still matches the replay row by row.
// MPPI too: its warm start follows the collector's episode numbers.
INSTANTIATE_TEST_SUITE_P(Envs, RealTransitions,
                         ::testing::Values(SearchingRun{1, search::PlannerKind::Tree}, SearchingRun{3, search::PlannerKind::Tree},
                                           SearchingRun{3, search::PlannerKind::Mppi}),
                         [](const auto& info) {
                           return fmt::format("{}envs_{}", info.param.num_envs, search::to_string(info.param.planner));
                         });

TEST(Training, BrokenCheckpointsAndConfigsGiveClearErrors) {
  auto config = toy_config("broken");
  config.train.env_steps = 40;
  config.train.start_steps = 20;
  config.train.eval_every = 0;
  config.train.eval_episodes = 1;
  TrainOptions options;
  options.demos = reach_expert_demos(2, 100).transitions;
  const auto summary = train(config, options);
  // Starting again under the same name is refused.
  EXPECT_NE(error_of([&] { train(config, options); }).find("--resume"), std::string::npos);
  // A resume with other network sizes names the problem: refused as an override, and caught by
  // the checkpoint's own check when the config was changed some other way.
  EXPECT_NE(error_of([&] { load_run_config_for_resume(summary.run_dir, {"critic.hidden_sizes=[8]"}); })
                .find("changes 'critic'"),
            std::string::npos);
  auto wider = load_run_config_for_resume(summary.run_dir, {});
  wider.critic.hidden_sizes = {8};
  TrainOptions resume = options;
  resume.resume = true;
  EXPECT_NE(error_of([&] { train(wider, resume); }).find("other network sizes"), std::string::npos);
  // A corrupted checkpoint.
  const auto checkpoint = fs::path(summary.run_dir) / "checkpoints" / "latest.pt";
  { std::ofstream(checkpoint, std::ios::trunc) << "not a checkpoint"; }
  auto same = load_run_config_for_resume(summary.run_dir, {});
  EXPECT_NE(error_of([&] { train(same, resume); }).find("corrupt"), std::string::npos);
  // Not a run folder; bad config values.
  EXPECT_NE(error_of([&] { load_run_config_for_resume("/nonexistent/run", {}); }).find("not a run folder"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_run_config({}, {"train.utd=0"}); }).find("train.utd"), std::string::npos);
  EXPECT_NE(error_of([&] { load_run_config({}, {"search.at=sometimes"}); }).find("sample, eval, both, none"),
            std::string::npos);
  // Search without a world model.
  auto searching = toy_config("no_world_model");
  searching.search.at = SearchAt::Both;
  EXPECT_NE(error_of([&] { train(searching, options); }).find("world_model.path"), std::string::npos);
}

TEST(Training, WilsonInterval) {
  const auto [low, high] = envs::wilson_interval(40, 50);
  EXPECT_NEAR(low, 0.670, 1e-3);   // by hand: centre 0.7786, half-width 0.1090
  EXPECT_NEAR(high, 0.888, 1e-3);
  EXPECT_EQ(envs::wilson_interval(0, 10).first, 0.0);
}

}  // namespace
}  // namespace qwm
