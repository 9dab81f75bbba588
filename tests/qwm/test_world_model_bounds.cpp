// The diagnostic world models of world_model.kind (docs/search.md "Bounds: identity and simulator
// world models"): identity returns its input; the simulator oracle predicts exactly what the real
// env does, steps any node, and makes a depth-1 search pick the move a toy's answer says; the
// policy, the evaluation and the training pass the envs' simulator states to it; an unknown kind is
// a one-line config error.
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <memory>
#include <vector>

#include "envs/experts/expert.h"
#include "envs/tasks/reach1d.h"
#include "error_of.h"
#include "qwm/config.h"
#include "qwm/evaluator.h"
#include "qwm/qwm_policy.h"
#include "qwm/reach_demos.h"
#include "qwm/trainer.h"
#include "qwm/world_model_bounds.h"
#include "reach_toy_config.h"
#include "search/tree_search.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

using qwm::test_util::error_of;

at::Generator generator() { return at::detail::createCPUGenerator(0); }

const std::vector<std::string> kLiftKeys{"robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"};

torch::Tensor row(const std::vector<float>& values) { return torch::tensor(values, torch::kFloat32).unsqueeze(0); }
torch::Tensor row(const std::vector<double>& values) { return torch::tensor(values, torch::kFloat64).unsqueeze(0); }

// The root of one env: its state vector and its simulator state.
search::State root_of(envs::Env& env, const envs::Observation& obs, const std::vector<std::string>& keys) {
  return search::State({row(observation_vector(obs, keys)), simulator_states({&env})});
}

TEST(WorldModelBounds, IdentityReturnsItsInputForEveryMember) {
  IdentityWorldModel identity;
  const search::State s({torch::randn({3, 2}), torch::randn({3, 5}, torch::kFloat64)});
  auto g = generator();
  const auto next = identity.step(s, torch::randn({3, 1}), 4, g);
  ASSERT_EQ(next.size(), 2u);
  EXPECT_TRUE(identity.is_deterministic());
  for (size_t m = 0; m < 2; ++m) {
    ASSERT_EQ(next[m].size(1), 4);
    EXPECT_EQ(next[m].dtype(), s[m].dtype());
    for (int64_t k = 0; k < 4; ++k) EXPECT_TRUE(torch::equal(next[m].select(1, k), s[m]));
  }
}

// The expert's lift episode; at every step the oracle, from the live env's root, predicts the step
// the env then really takes with the same action: equal to the last bit, state vector and
// simulator state, through the grasp and the lift.
TEST(WorldModelBounds, SimulatorPredictsExactlyWhatTheRealEnvDoesOnLift) {
  auto env = make_task_env("lift", 0);
  SimulatorWorldModel oracle(make_task_env("lift", 0), kLiftKeys);
  auto expert = envs::make_expert("lift", "ph", 4);
  auto obs = env->reset(4);
  auto g = generator();
  int steps = 0;
  for (bool over = false; !over; ++steps) {
    // The search's actions are float32: the env steps the same values.
    const auto action = torch::tensor(expert->act(obs, *env), torch::kFloat32).unsqueeze(0);
    const auto predicted = oracle.step(root_of(*env, obs, kLiftKeys), action, 2, g);
    const auto a = action.to(torch::kFloat64)[0];
    const auto result = env->step({a.data_ptr<double>(), a.data_ptr<double>() + 7});
    for (int64_t k = 0; k < 2; ++k) {
      ASSERT_TRUE(torch::equal(predicted[0].select(1, k), row(observation_vector(result.obs, kLiftKeys))))
          << "state vector at step " << steps;
      ASSERT_TRUE(torch::equal(predicted[1].select(1, k), row(simulator_state(*env)))) << "simulator state at step " << steps;
    }
    obs = result.obs;
    over = result.terminated || result.truncated;
    if (over) {
      EXPECT_TRUE(result.success) << "the expert should lift the cube";
    }
  }
  EXPECT_EQ(oracle.rows_stepped(), steps);
  EXPECT_GT(steps, 20);
}

// reach1d: x' = clip(x + 0.2 a, -1, 1), success when |x' - g| < 0.1 ends the episode; horizon 2.
TEST(WorldModelBounds, SimulatorStepsAnyNodeWhateverTheEpisodeOfItsOwnEnv) {
  SimulatorWorldModel oracle(make_task_env("reach1d", 2), {});
  auto g = generator();
  // Five copies of a node whose step succeeds: each would end the oracle env's episode, and the
  // horizon of 2 is passed, yet every row is stepped from its own state alike.
  const auto states = torch::tensor({0.0f, 0.15f}).repeat({5, 1});
  const auto simulator = torch::tensor({0.0, 0.15}, torch::kFloat64).repeat({5, 1});
  const auto next = oracle.step(search::State({states, simulator}), torch::ones({5, 1}), 1, g);
  for (int64_t r = 0; r < 5; ++r) {
    EXPECT_NEAR(next[0][r][0][0].item<float>(), 0.2f, 1e-6);
    EXPECT_NEAR(next[1][r][0][0].item<double>(), 0.2, 1e-12);
    EXPECT_EQ(next[1][r][0][1].item<double>(), 0.15);
  }
  // A NaN action gives a NaN state (ranked last by the search) and leaves the simulator state.
  const auto nan = oracle.step(search::State({states.narrow(0, 0, 1), simulator.narrow(0, 0, 1)}),
                               torch::full({1, 1}, std::nan("")), 1, g);
  EXPECT_TRUE(torch::isnan(nan[0]).all().item<bool>());
  EXPECT_TRUE(torch::equal(nan[1][0][0], simulator[0]));
  // Without the simulator member it names what is missing.
  EXPECT_NE(error_of([&] { oracle.step(search::State(states), torch::ones({5, 1}), 1, g); }).find("simulator state"),
            std::string::npos);
}

// Candidates {0, -1, +1, 0.5} at every node, Q(s, a) = -|x - g| (the state alone): at depth 0 and
// with the identity model every candidate ties and the first wins; with the simulator at depth 1
// the search takes the move that lands nearest the goal.
struct FixedCandidates : search::ActionSampler {
  torch::Tensor sample(const search::State& s, int64_t n, at::Generator&) override {
    const auto table = torch::tensor({0.0f, -1.0f, 1.0f, 0.5f}).narrow(0, 0, n);
    return table.view({1, n, 1}).expand({s.batch_size(), n, 1}).contiguous();
  }
};
struct DistanceToGoal : search::Critic {
  torch::Tensor q(const search::State& s, const torch::Tensor&) override {
    return -(s[0].select(1, 0) - s[0].select(1, 1)).abs();
  }
};

search::SearchResult reach_search(search::WorldModel& world, int64_t depth) {
  FixedCandidates sampler;
  DistanceToGoal critic;
  search::SearchParams params;
  params.n = 4, params.k = 3, params.depth = depth, params.beam = 1, params.n_leaf = 1, params.lambda = 0.1;
  search::TreeSearch search(params, {&sampler, &world, &critic, nullptr});
  // Root 0: x 0, g 0.18 -> x' 0, -0.2, 0.2, 0.1: best +1 (index 2). Root 1: x 0.5, g 0.32 -> x'
  // 0.5, 0.3, 0.7, 0.6: best -1 (index 1).
  const auto s = torch::tensor({0.0f, 0.18f, 0.5f, 0.32f}).view({2, 2});
  auto g = generator();
  return search.search(search::State({s, s.to(torch::kFloat64)}), g);
}

TEST(WorldModelBounds, SearchWithTheSimulatorAtDepthOneTakesTheMoveNearestTheGoal) {
  SimulatorWorldModel oracle(make_task_env("reach1d", 30), {});
  const auto r = reach_search(oracle, 1);
  EXPECT_EQ(r.index[0].item<int64_t>(), 2);
  EXPECT_EQ(r.index[1].item<int64_t>(), 1);
  // Q_ts = Q(s_0) + lambda Q(s_1): -0.18 - 0.1 |x' - g| for root 0.
  const std::vector<double> distance{0.18, 0.38, 0.02, 0.08};
  for (int64_t c = 0; c < 4; ++c) EXPECT_NEAR(r.scores[0][c].item<double>(), -0.18 - 0.1 * distance[c], 1e-6);
  EXPECT_EQ(oracle.rows_stepped(), 2 * 4);  // deterministic: one row per root candidate, not K

  IdentityWorldModel identity;
  for (int64_t depth : {0, 1}) {
    const auto tied = reach_search(identity, depth);
    EXPECT_EQ(tied.index[0].item<int64_t>(), 0) << "depth " << depth;
    EXPECT_EQ(tied.index[1].item<int64_t>(), 0) << "depth " << depth;
  }
}

RunConfig reach_config(const std::string& kind, int64_t depth) {
  auto config = load_run_config({std::string(QWM_SOURCE_DIR) + "/configs/reach1d/rlpd.yaml"},
                                {"world_model.kind=" + kind, "search.at=eval", fmt::format("search.depth={}", depth),
                                 "search.n=4", "search.k=1", "search.n_leaf=2"});
  return config;
}

TEST(WorldModelBounds, ThePolicyBuildsTheKindTheConfigNamesAndSearchesFromTheEnvsStates) {
  auto agent = make_agent(reach_config("learned", 0), 2, 1);
  // identity and simulator need no world_model.path at any depth; learned does past depth 0.
  EXPECT_NE(error_of([&] { make_policy(reach_config("learned", 2), *agent, 2, 1); }).find("world_model.path"),
            std::string::npos);
  EXPECT_FALSE(make_policy(reach_config("learned", 0), *agent, 2, 1)->needs_simulator_states());
  auto identity = make_policy(reach_config("identity", 2), *agent, 2, 1);
  EXPECT_FALSE(identity->needs_simulator_states());
  EXPECT_EQ(identity->act(torch::tensor({0.0f, 0.5f}).view({1, 2}), ActMode::Eval).size(0), 1);

  auto oracle = make_policy(reach_config("simulator", 1), *agent, 2, 1);
  ASSERT_TRUE(oracle->needs_simulator_states());
  const auto obs = torch::tensor({0.0f, 0.5f, 0.3f, -0.2f}).view({2, 2});
  const auto decision = oracle->decide(obs, ActMode::Eval, false, {}, obs.to(torch::kFloat64));
  ASSERT_TRUE(decision.search.has_value());
  EXPECT_EQ(decision.action.sizes(), (std::vector<int64_t>{2, 1}));
  EXPECT_NE(error_of([&] { oracle->act(obs, ActMode::Eval); }).find("simulator states"), std::string::npos);

  // An evaluation hands the envs' states to the oracle's policy.
  EvalOptions eval;
  eval.episodes = 4;
  const auto result = evaluate(*oracle, [] { return make_task_env("reach1d", 30); }, {}, eval);
  EXPECT_EQ(result.episodes, 4);
}

// Training with the oracle's search: env 0 of the factory is the training env, env 1 the oracle's.
// The replay holds exactly the training env's transitions; the oracle's steps never reach it.
TEST(WorldModelBounds, TrainingWithTheSimulatorStoresOnlyRealTransitions) {
  auto config = reach_toy_config("oracle_training", "qwm_bounds_runs");
  config.train.env_steps = 120;
  config.train.start_steps = 40;
  config.train.eval_every = 0;
  config.train.eval_episodes = 2;
  config.world_model.kind = WorldModelKind::Simulator;
  config.search.at = SearchAt::Both;
  config.search.params.depth = 1, config.search.params.n = 4, config.search.params.n_leaf = 2;
  std::vector<std::unique_ptr<std::vector<Transition>>> logs;
  std::vector<envs::Env*> made;
  struct CountingEnv : envs::ReachEnv {
    explicit CountingEnv(std::vector<Transition>* log) : envs::ReachEnv(30), log(log) {}
    envs::StepResult step(const std::vector<double>& action) override {
      const auto before = get_state();
      auto result = envs::ReachEnv::step(action);
      log->push_back({{float(before[0]), float(before[1])}, {float(action[0])}, {}, result.reward, result.terminated,
                      result.truncated});
      return result;
    }
    std::vector<Transition>* log;
  };
  TrainOptions options;
  options.make_env = [&] {
    logs.push_back(std::make_unique<std::vector<Transition>>());
    return std::make_unique<CountingEnv>(logs.back().get());
  };
  Batch contents;
  options.on_finish = [&](const ReplayBuffer& replay) { contents = replay.online().contents(); };
  const auto summary = train(config, options);
  ASSERT_GE(logs.size(), 2u);
  const auto& training = *logs[0];
  EXPECT_GT(logs[1]->size(), training.size()) << "the oracle's env steps N rows per decision";
  ASSERT_EQ(contents.size(), summary.env_steps);
  ASSERT_EQ(static_cast<int64_t>(training.size()), summary.env_steps);
  for (int64_t i = 0; i < summary.env_steps; ++i) {
    EXPECT_FLOAT_EQ(contents.obs[i][0].item<float>(), training[static_cast<size_t>(i)].obs[0]);
    EXPECT_NEAR(contents.actions[i][0].item<float>(), std::clamp(training[static_cast<size_t>(i)].action[0], -1.0f, 1.0f),
                1e-6);
  }
}

// qwm eval --compare-search on a small trained reach run: depth 0, the identity model and the
// oracle side by side, each against the same search-off episodes.
TEST(WorldModelBounds, CompareSearchRunsEveryKindOnARunFolder) {
  auto config = reach_toy_config("bounds_compare", "qwm_bounds_runs");
  config.train.env_steps = 200;
  config.train.start_steps = 50;
  config.train.eval_every = 0;
  config.train.eval_episodes = 2;
  TrainOptions options;
  options.demos = reach_expert_demos(5, 100).transitions;
  const auto summary = train(config, options);
  EvalRunOptions eval;
  eval.eval.episodes = 8;
  eval.overrides = {"search.n=4", "search.k=1", "search.n_leaf=2"};
  const auto c = compare_search(summary.run_dir, eval,
                                {{"search.depth=0"},
                                 {"world_model.kind=identity", "search.depth=1"},
                                 {"world_model.kind=simulator", "search.depth=1"}});
  ASSERT_EQ(c.variants.size(), 3u);
  EXPECT_EQ(c.variants[0].world_model, "learned");
  EXPECT_EQ(c.variants[1].world_model, "identity");
  EXPECT_EQ(c.variants[2].world_model, "simulator");
  EXPECT_EQ(c.variants[2].depth, 1);
  for (const auto& v : c.variants) EXPECT_EQ(v.on.episodes, 8);
}

TEST(WorldModelBounds, AnUnknownKindIsAOneLineConfigError) {
  const auto message = error_of([] { load_run_config({}, {"world_model.kind=oracle"}); });
  EXPECT_NE(message.find("world_model.kind"), std::string::npos) << message;
  EXPECT_NE(message.find("oracle"), std::string::npos) << message;
  EXPECT_NE(message.find("learned, identity, simulator"), std::string::npos) << message;
  EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  EXPECT_EQ(load_run_config({}, {}).world_model.kind, WorldModelKind::Learned);
  EXPECT_EQ(load_run_config({}, {"world_model.kind=simulator"}).world_model.kind, WorldModelKind::Simulator);
}

}  // namespace
}  // namespace qwm
