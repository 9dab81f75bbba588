// MPPI (search/mppi.h) on toys whose answer is known by hand, and the network-row count in which
// its budget is matched to the tree search's.
#include <gtest/gtest.h>

#include <torch/torch.h>

#include <cmath>
#include <limits>
#include <vector>

#include "search/mppi.h"
#include "search/tree_search.h"
#include "toy_models.h"

namespace qwm::search {
namespace {

using toy::kDim;

// Counts the (state, action) rows it proposes; the actions are the table sampler's.
struct CountingSampler : toy::TableSampler {
  int64_t rows = 0;
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override {
    rows += states.batch_size() * n;
    return TableSampler::sample(states, n, generator);
  }
};

// Counts the rows it scores; Q as GoalCritic.
struct CountingCritic : toy::GoalCritic {
  int64_t rows = 0;
  torch::Tensor q(const State& states, const torch::Tensor& a) override {
    rows += a.size(0);
    return GoalCritic::q(states, a);
  }
};

// r(s, a) = -|a - target|^2: the best action is `target` wherever the state is.
struct QuadraticReward : RewardModel {
  std::vector<double> target{0.5, -0.3};
  torch::Tensor reward(const State&, const torch::Tensor& a) override {
    return -(a - torch::tensor(target, a.options())).pow(2).sum(1);
  }
};

// Q = 0: the sequence value is the reward alone.
struct ZeroCritic : Critic {
  torch::Tensor q(const State& states, const torch::Tensor&) override {
    return torch::zeros({states.batch_size()}, toy::options());
  }
};

struct NanCritic : Critic {
  torch::Tensor q(const State& states, const torch::Tensor&) override {
    return torch::full({states.batch_size()}, std::numeric_limits<double>::quiet_NaN(), toy::options());
  }
};

MppiParams small(int64_t horizon, int64_t iterations) {
  MppiParams p;
  p.horizon = horizon;
  p.iterations = iterations;
  p.samples = 256;
  p.policy_samples = 4;
  p.elites = 16;
  return p;
}

double distance(const torch::Tensor& a, const std::vector<double>& b) {
  return (a - torch::tensor(b, a.options())).norm().item<double>();
}

TEST(Mppi, FindsTheOptimumOfAQuadraticRewardInAFewIterations) {
  toy::TableSampler sampler;
  sampler.table = {{-0.9, 0.9}};  // the policy proposes far from the optimum (0.5, -0.3)
  toy::LinearWorldModel world;
  ZeroCritic critic;
  QuadraticReward reward;
  const SearchModels models{&sampler, &world, &critic, &reward};
  const auto root = State(toy::root_states(3));
  double error_after_one = 0, error_after_six = 0;
  for (int64_t iterations : {1, 6}) {
    MppiPlanner mppi(small(1, iterations), models, kDim);
    auto generator = toy::make_generator(3);
    const auto result = mppi.plan(root, generator, {});
    double worst = 0;
    for (int64_t b = 0; b < 3; ++b) worst = std::max(worst, distance(result.action[b], reward.target));
    (iterations == 1 ? error_after_one : error_after_six) = worst;
    EXPECT_LT(distance(mppi.last_mean()[0][0], reward.target), iterations == 1 ? 1.0 : 0.05);
  }
  EXPECT_LT(error_after_six, 0.1);
  EXPECT_LT(error_after_six, error_after_one);
}

TEST(Mppi, TheTerminalCriticRanksTheSequencesOfEveryRoot) {
  // Horizon 1, no reward: G = discount Q(s_1, pi(s_1)) with s_1 = s_0 + a and the table policy's
  // a' = 0, so G = -discount |s_0 + a - g|^2, best at a = g - s_0 for each root separately.
  toy::TableSampler sampler;
  sampler.table = {{0.0, 0.0}};
  toy::LinearWorldModel world;
  toy::GoalCritic critic;
  const auto states = toy::root_states(4);
  MppiPlanner mppi(small(1, 6), {&sampler, &world, &critic, nullptr}, kDim);
  auto generator = toy::make_generator(5);
  const auto result = mppi.plan(State(states), generator, {});
  for (int64_t b = 0; b < 4; ++b) {
    const auto best = torch::tensor(critic.goal, toy::options()) - states[b];
    EXPECT_LT((result.action[b] - best).norm().item<double>(), 0.1) << "root " << b;
  }
  EXPECT_EQ(result.candidates.sizes(), (std::vector<int64_t>{4, 16, kDim}));
  EXPECT_EQ(result.scores.sizes(), (std::vector<int64_t>{4, 16}));
  EXPECT_FALSE(result.all_nan.any().item<bool>());
}

TEST(Mppi, AContinuingEpisodeStartsFromItsPreviousMeanShiftedByOneStep) {
  // std 0: every sampled sequence is the mean itself, so the sampled candidates show where the
  // mean started.
  toy::TableSampler sampler;
  sampler.table = {{0.3, -0.2}};
  toy::LinearWorldModel world;
  toy::GoalCritic critic;
  auto params = small(3, 1);
  params.min_std = params.max_std = 0;
  params.samples = 4, params.policy_samples = 1, params.elites = 2;
  MppiPlanner mppi(params, {&sampler, &world, &critic, nullptr}, kDim);
  auto generator = toy::make_generator(1);
  const auto root = State(toy::root_states(1));
  const auto first = mppi.plan(root, generator, {{}, {7}, false});
  const auto mean = mppi.last_mean()[0].clone();  // [H, A]
  const auto sampled_start = [&](const SearchResult& r) {  // a sampled (non-policy) elite's first action
    for (int64_t e = 0; e < r.candidates.size(1); ++e)
      if (!torch::allclose(r.candidates[0][e], torch::tensor({0.3, -0.2}, toy::options()))) return r.candidates[0][e];
    return r.candidates[0][0];
  };
  EXPECT_TRUE(torch::allclose(sampled_start(first), torch::zeros({kDim}, toy::options())));
  const auto second = mppi.plan(root, generator, {{}, {7}, false});
  EXPECT_TRUE(torch::allclose(sampled_start(second), mean[1]));
  // Another episode, or after reset(), starts cold.
  const auto other = mppi.plan(root, generator, {{}, {8}, false});
  EXPECT_TRUE(torch::allclose(sampled_start(other), torch::zeros({kDim}, toy::options())));
  mppi.plan(root, generator, {{}, {8}, false});
  mppi.reset();
  const auto cold = mppi.plan(root, generator, {{}, {8}, false});
  EXPECT_TRUE(torch::allclose(sampled_start(cold), torch::zeros({kDim}, toy::options())));
}

TEST(Mppi, CentredOnThePolicyTheSamplesStartAtPolicySequenceZero) {
  toy::TableSampler sampler;
  sampler.table = {{0.3, -0.2}};
  toy::LinearWorldModel world;
  toy::GoalCritic critic;
  auto params = small(2, 1);
  params.min_std = params.max_std = 0;  // the samples are the mean itself
  params.samples = 4, params.policy_samples = 1, params.elites = 4, params.centre_on_policy = true;
  MppiPlanner mppi(params, {&sampler, &world, &critic, nullptr}, kDim);
  auto generator = toy::make_generator(1);
  const auto result = mppi.plan(State(toy::root_states(2)), generator, {{}, {3, 4}, false});
  const auto policy_action = torch::tensor({0.3, -0.2}, toy::options());
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t e = 0; e < 4; ++e) EXPECT_TRUE(torch::allclose(result.candidates[b][e], policy_action));
  params.policy_samples = 0;
  EXPECT_THROW(params.validate(), std::invalid_argument);
}

TEST(Mppi, SameSeedSameDecisionAndExplorationAddsNoise) {
  toy::NoisySampler sampler;
  sampler.table = {{0.1, 0.2}};
  toy::LinearWorldModel world;
  toy::WavyCritic critic;
  MppiPlanner mppi(small(2, 3), {&sampler, &world, &critic, nullptr}, kDim);
  const auto root = State(toy::root_states(2));
  auto g1 = toy::make_generator(11), g2 = toy::make_generator(11), g3 = toy::make_generator(11);
  const auto a = mppi.plan(root, g1, {}).action;
  const auto b = mppi.plan(root, g2, {}).action;
  EXPECT_TRUE(torch::equal(a, b));
  const auto explored = mppi.plan(root, g3, {{}, {}, true}).action;
  EXPECT_FALSE(torch::equal(a, explored));
  EXPECT_LE(explored.abs().max().item<double>(), 1.0);
}

TEST(Mppi, TheAnchorIsTheFirstActionOfPolicySequenceZero) {
  toy::TableSampler sampler;
  sampler.table = {{-0.9, 0.9}};
  toy::LinearWorldModel world;
  NanCritic critic;  // no sequence has a value: the planner follows policy sequence 0
  MppiPlanner mppi(small(2, 2), {&sampler, &world, &critic, nullptr}, kDim);
  auto generator = toy::make_generator(2);
  const auto anchor = torch::tensor({{0.25, -0.5}, {0.1, 0.1}}, toy::options());
  const auto result = mppi.plan(State(toy::root_states(2)), generator, {anchor, {}, false});
  EXPECT_TRUE(result.all_nan.all().item<bool>());
  EXPECT_TRUE(torch::equal(result.index, torch::zeros({2}, torch::kLong)));
  EXPECT_TRUE(torch::allclose(result.action, anchor));
}

TEST(Mppi, NetworkRowsCountWhatBothPlannersAskOfTheNetworks) {
  const auto root = State(toy::root_states(3));
  for (bool deterministic : {true, false}) {
    for (int64_t beam : {0, 1, 2}) {
      CountingSampler sampler;
      toy::LinearWorldModel world;
      world.deterministic = deterministic;
      CountingCritic critic;
      SearchParams params;
      params.n = 3, params.k = 2, params.depth = 2, params.beam = beam, params.n_leaf = 2;
      TreeSearch tree(params, {&sampler, &world, &critic, nullptr});
      auto generator = toy::make_generator(0);
      tree.search(root, generator);
      EXPECT_EQ(sampler.rows + critic.rows + world.rows, 3 * network_rows(params, deterministic))
          << "beam " << beam << " deterministic " << deterministic;
    }
  }
  CountingSampler sampler;
  toy::LinearWorldModel world;
  CountingCritic critic;
  auto params = small(3, 2);
  MppiPlanner mppi(params, {&sampler, &world, &critic, nullptr}, kDim);
  auto generator = toy::make_generator(0);
  mppi.plan(root, generator, {});
  EXPECT_EQ(sampler.rows + critic.rows + world.rows, 3 * network_rows(params));
}

TEST(Mppi, MatchedSamplesSpendTheTreeSearchsRows) {
  // The paper's tree (N 8, K 8, D 4, J 1, N_leaf 8): 16 at the root, then per depth 64 world-model
  // rows and 2 x 8 x 8 x 8 sampler and critic rows: 16 + 4 x 1088 = 4368.
  EXPECT_EQ(network_rows(SearchParams{}, false), 4368);
  // TD-MPC2's MPPI: 24 policy sequences of 3 sampler and 2 world-model rows, then 6 iterations of
  // 512 sequences of 3 world-model rows, 1 sampler and 1 critic row.
  EXPECT_EQ(network_rows(MppiParams{}), 24 * 5 + 6 * 512 * 5);
  EXPECT_EQ(matched_samples(MppiParams{}, 4368), (4368 - 120) / 30);
  auto matched = MppiParams{};
  matched.samples = matched_samples(matched, 4368);
  EXPECT_LE(network_rows(matched), 4368);
  EXPECT_GT(network_rows(matched) + 30, 4368);
  EXPECT_THROW(matched_samples(MppiParams{}, 200), std::invalid_argument);  // not even the policy's sequences fit
}

TEST(Mppi, BadParametersNameTheField) {
  auto expect_error = [](MppiParams p, const std::string& field) {
    try {
      p.validate();
      ADD_FAILURE() << "no error for " << field;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    }
  };
  auto p = MppiParams{};
  p.horizon = 0;
  expect_error(p, "horizon");
  p = MppiParams{}, p.policy_samples = 512;
  expect_error(p, "policy_samples");
  p = MppiParams{}, p.temperature = std::nan("");
  expect_error(p, "temperature");
  p = MppiParams{}, p.max_std = 0.01;
  expect_error(p, "max_std");
  p = MppiParams{}, p.samples = 0;
  expect_error(p, "samples");
}

}  // namespace
}  // namespace qwm::search
