// The model-free baselines (idql, fql, awr, dsrl, qsm, qam): their defining losses against values worked out by
// hand on two-row fixtures, awr's V-only critic, their config errors, and a short training on the
// reach toy for each (tests/qwm/test_agents.cpp runs the checks every agent shares).
#include <ATen/CPUGeneratorImpl.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <filesystem>

#include "qwm/agent.h"
#include "qwm/baseline_losses.h"
#include "qwm/qwm_policy.h"
#include "qwm/reach_demos.h"
#include "qwm/run_config.h"
#include "search/adapters.h"
#include "qwm/trainer.h"
#include "error_of.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

// d = target - prediction = [1, -2], tau = 0.9: (0.9 * 1 + 0.1 * 4) / 2 = 0.65. The gradient on
// the predictions is -2 w d / 2 = [-0.9, +0.2]: the prediction below its target rises nine times
// faster than the one above falls.
TEST(BaselineLosses, ExpectileLossByHand) {
  const auto prediction = torch::zeros({2}, torch::requires_grad());
  const auto target = torch::tensor({1.f, -2.f});
  const auto loss = expectile_loss(target - prediction, 0.9);
  EXPECT_NEAR(loss.item<double>(), 0.65, 1e-6);
  loss.backward();
  EXPECT_NEAR(prediction.grad()[0].item<double>(), -0.9, 1e-6);
  EXPECT_NEAR(prediction.grad()[1].item<double>(), 0.2, 1e-6);
  // tau = 0.5 is half the mean squared error (plain TD regression).
  EXPECT_NEAR(expectile_loss(target, 0.5).item<double>(), 0.5 * (1 + 4) / 2, 1e-6);
}

// mu = [0.5, -0.2], flow = [0.3, 0.0], Q = c * mu with c = [2, 1], alpha = 10:
// distill = (0.2^2 + 0.2^2) / 2 = 0.04, mean Q = (1.0 - 0.2) / 2 = 0.4, total = 0.4 - 0.4 = 0.
// d total / d mu = alpha (mu - flow) - c / 2 = [2 - 1, -2 - 0.5] = [1, -2.5].
TEST(BaselineLosses, FqlPolicyLossByHand) {
  const auto mu = torch::tensor({{0.5f}, {-0.2f}}, torch::requires_grad());
  const auto flow = torch::tensor({{0.3f}, {0.0f}});
  const auto c = torch::tensor({2.f, 1.f});
  const auto loss = fql_policy_loss(mu, flow, c * mu.squeeze(1), 10.0, false);
  EXPECT_NEAR(loss.distill.item<double>(), 0.04, 1e-6);
  EXPECT_NEAR(loss.q_term.item<double>(), -0.4, 1e-6);
  EXPECT_NEAR(loss.total.item<double>(), 0.0, 1e-6);
  loss.total.backward();
  EXPECT_NEAR(mu.grad()[0][0].item<double>(), 1.0, 1e-5);
  EXPECT_NEAR(mu.grad()[1][0].item<double>(), -2.5, 1e-5);
  // Normalised: the Q term is divided by mean |Q| = (1.0 + 0.2) / 2 = 0.6 (without gradient).
  const auto normalized = fql_policy_loss(mu, flow, c * mu.squeeze(1), 10.0, true);
  EXPECT_NEAR(normalized.q_term.item<double>(), -0.4 / 0.6, 1e-5);
}

TEST(BaselineLosses, AdvantageWeightsByHand) {
  const auto advantage = torch::tensor({0.f, 1.f, 10.f}, torch::requires_grad());
  const auto weights = advantage_weights(advantage, 1.0, 20.0);
  EXPECT_FALSE(weights.requires_grad());
  EXPECT_NEAR(weights[0].item<double>(), 1.0, 1e-6);
  EXPECT_NEAR(weights[1].item<double>(), std::exp(1.0), 1e-5);
  EXPECT_NEAR(weights[2].item<double>(), 20.0, 1e-6);  // e^10 capped
  EXPECT_NEAR(advantage_weights(advantage, 0.5, 100.0)[1].item<double>(), std::exp(2.0), 1e-4);
}

// The weighted flow-matching loss is linear in the weights: w = [1, 1] is plain BC, and the loss
// of [1, 0] plus that of [0, 1] (same noise) is the loss of [1, 1].
TEST(BaselineLosses, WeightedFlowRegressionIsLinearInTheWeights) {
  models::FlowPolicyOptions options;
  options.state_dim = 2;
  options.action_dim = 1;
  options.width = 16;
  options.blocks = 1;
  options.time_embedding_dim = 8;
  torch::manual_seed(1);
  models::FlowPolicy flow(options);
  const auto s = torch::tensor({{0.1f, -0.3f}, {0.7f, 0.2f}});
  const auto a = torch::tensor({{0.5f}, {-0.8f}});
  auto loss_with = [&](const torch::Tensor& weights) {
    at::Generator generator = at::detail::createCPUGenerator(11);
    return flow->bc_loss(s, a, generator, weights).item<double>();
  };
  at::Generator generator = at::detail::createCPUGenerator(11);
  const double plain = flow->bc_loss(s, a, generator).item<double>();
  EXPECT_NEAR(loss_with(torch::ones({2})), plain, 1e-6);
  EXPECT_NEAR(loss_with(torch::tensor({1.f, 0.f})) + loss_with(torch::tensor({0.f, 1.f})), plain, 1e-6);
  EXPECT_NEAR(loss_with(torch::tensor({2.f, 0.f})), 2 * loss_with(torch::tensor({1.f, 0.f})), 1e-6);
  EXPECT_THROW(loss_with(torch::ones({3})), std::invalid_argument);
}

// QSM through the flow's implied noise prediction eps_hat = x_t - t v. Row 1: x_t 0.5, t 0.5,
// v 0.4, x0 0.1, dQ 0.2: eps_hat = 0.3, bc = 0.2^2, score = (0.3 + 3 * 0.2)^2 = 0.81. Row 2: x_t -0.2,
// t 1, v 0, x0 0.3, dQ -0.1: eps_hat = -0.2, bc = 0.5^2, score = (-0.2 - 0.3)^2 = 0.25. With
// beta 3, bc_weight 10: bc = 0.145, score = 0.53, total = 1.98. d total / d v_i = -t_i (2 bc_weight
// (eps_hat - x0) + 2 (eps_hat + beta dQ)) / 2 = [-0.5 (4 + 1.8) / 2, -(-10 - 1) / 2] = [-1.45, 5.5].
TEST(BaselineLosses, QsmLossByHand) {
  const auto v = torch::tensor({{0.4f}, {0.0f}}, torch::requires_grad());
  const auto x_t = torch::tensor({{0.5f}, {-0.2f}}), t = torch::tensor({{0.5f}, {1.0f}});
  const auto x0 = torch::tensor({{0.1f}, {0.3f}}), dq = torch::tensor({{0.2f}, {-0.1f}});
  const auto loss = qsm_loss(v, x_t, t, x0, dq, 3.0, 10.0);
  EXPECT_NEAR(loss.bc.item<double>(), 0.145, 1e-6);
  EXPECT_NEAR(loss.score.item<double>(), 0.53, 1e-6);
  EXPECT_NEAR(loss.total.item<double>(), 1.98, 1e-5);
  loss.total.backward();
  EXPECT_NEAR(v.grad()[0][0].item<double>(), -1.45, 1e-5);
  EXPECT_NEAR(v.grad()[1][0].item<double>(), 5.5, 1e-5);
}

// QAM's adjoint matching with a zero base velocity, fine = base and Q(s, a) = c . a: the base's
// drift is -x / (t + h), so adj_i = adj_{i+1} (1 - h / (t_i + h)) = adj_{i+1} i / (i + 1) and
// adj_i = -beta c i / K whatever the rollout; the loss is sum_i sigma_i^2 beta^2 |c|^2 (i / K)^2
// with sigma_i^2 = 2 (K - i + 1) / (i + 1). A fine-tuned velocity offset w gets the gradient
// sum_i 4 adj_i = -4 beta c sum_i i / K at w = 0: descending it moves the velocity along +c,
// towards higher Q.
TEST(BaselineLosses, AdjointMatchingByHand) {
  constexpr int64_t K = 4;
  const double beta = 0.5;
  const auto c = torch::tensor({1.f, -2.f});
  const auto offset = torch::zeros({2}, torch::requires_grad());
  const VelocityField base = [](const torch::Tensor&, const torch::Tensor& x, const torch::Tensor&) {
    return torch::zeros_like(x);
  };
  const VelocityField fine = [&](const torch::Tensor&, const torch::Tensor& x, const torch::Tensor&) {
    return torch::zeros_like(x) + offset;
  };
  const ActionValue q = [&](const torch::Tensor&, const torch::Tensor& a) { return (a * c).sum(1); };
  at::Generator generator = at::detail::createCPUGenerator(3);
  const auto s = torch::zeros({5, 1});
  const auto loss = adjoint_matching_loss(fine, base, q, s, 2, K, beta, generator);
  double expected = 0, index_sum = 0;
  for (int i = 0; i < K; ++i) {
    expected += 2.0 * (K - i + 1) / (i + 1) * beta * beta * 5.0 * (double(i) / K) * (double(i) / K);
    index_sum += double(i) / K;
  }
  EXPECT_NEAR(loss.item<double>(), expected, 1e-4 * expected);
  loss.backward();
  EXPECT_TRUE(torch::allclose(offset.grad(), -4 * beta * index_sum * c, 1e-4, 1e-5)) << offset.grad();
}

RunConfig small_config(const std::string& agent) {
  auto config = load_run_config({std::string(QWM_SOURCE_DIR) + "/configs/reach1d/" + agent + ".yaml"}, {});
  config.train.progress = false;
  return config;
}

// An untrained world model of the reach toy's sizes (state 2, action 1).
std::shared_ptr<search::DynamicsWorldModel> reach_world_model() {
  models::DynamicsModelOptions options;
  options.state_dim = 2, options.action_dim = 1, options.hidden_sizes = {16};
  return std::make_shared<search::DynamicsWorldModel>(models::DynamicsModel(options));
}

// awr has no Q: q_estimate is V(s) whatever the action, with no spread.
TEST(Baselines, AwrScoresStatesNotActions) {
  auto agent = make_agent(small_config("awr"), 2, 1);
  const auto obs = torch::randn({4, 2});
  const auto a = agent->q_estimate(obs, torch::full({4, 1}, -1.f));
  const auto b = agent->q_estimate(obs, torch::full({4, 1}, 1.f));
  EXPECT_TRUE(torch::equal(a.q, b.q));
  EXPECT_TRUE(torch::equal(a.spread, torch::zeros({4})));
  const search::State states(obs);
  EXPECT_TRUE(torch::equal(agent->search_critic().q(states, torch::zeros({4, 1})), a.q));
}

// QWM on top of each baseline: the search draws from the agent's own sampler, scores with its
// search critic (V for awr) and returns actions in bounds.
TEST(Baselines, TheSearchRunsOnTopOfEachBaseline) {
  const auto world = reach_world_model();
  search::SearchParams params;
  params.n = 4, params.k = 1, params.depth = 2, params.beam = 1, params.n_leaf = 2;
  for (const std::string kind : {"idql", "fql", "awr", "dsrl", "qsm", "qam"}) {
    auto agent = make_agent(small_config(kind), 2, 1);
    QwmPolicy policy(*agent, params, SearchAt::Both, world);
    const auto actions = policy.act(torch::randn({3, 2}), ActMode::Sample);
    EXPECT_EQ(actions.sizes(), (torch::IntArrayRef{3, 1})) << kind;
    EXPECT_LE(actions.abs().max().item<float>(), 1.f) << kind;
    EXPECT_EQ(policy.search_calls(), 1) << kind;
  }
}

// The same with MPPI as the planner (search.planner = mppi), its samples matched to that tree.
TEST(Baselines, MppiRunsOnTopOfEachBaseline) {
  const auto world = reach_world_model();
  SearchConfig search;
  search.at = SearchAt::Both;
  search.params.n = 8, search.params.k = 1, search.params.depth = 2, search.params.beam = 1, search.params.n_leaf = 8;
  search.planner = search::PlannerKind::Mppi;
  search.mppi.horizon = 2, search.mppi.iterations = 2, search.mppi.samples = 0, search.mppi.policy_samples = 2;
  search.mppi.elites = 4;
  for (const std::string kind : {"rlpd", "idql", "fql", "awr", "dsrl", "qsm", "qam"}) {
    auto agent = make_agent(small_config(kind), 2, 1);
    QwmPolicy policy(*agent, search, world, 1);
    const auto actions = policy.act(torch::randn({3, 2}), ActMode::Sample, {0, 1, 2});
    EXPECT_EQ(actions.sizes(), (torch::IntArrayRef{3, 1})) << kind;
    EXPECT_LE(actions.abs().max().item<float>(), 1.f) << kind;
  }
  search.params.n = 1, search.params.n_leaf = 1;  // a tree of 8 rows leaves MPPI no sampled sequence
  auto agent = make_agent(small_config("rlpd"), 2, 1);
  EXPECT_THROW(QwmPolicy(*agent, search, world, 1), std::invalid_argument);
}

// And with EfficientZero V2's sampled Gumbel search (search.planner = gumbel), small.
TEST(Baselines, GumbelSearchRunsOnTopOfEachBaseline) {
  const auto world = reach_world_model();
  SearchConfig search;
  search.at = SearchAt::Both;
  search.planner = search::PlannerKind::Gumbel;
  search.gumbel.root_samples = 4, search.gumbel.policy_samples = 2, search.gumbel.simulations = 8;
  for (const std::string kind : {"rlpd", "idql", "fql", "awr", "dsrl", "qsm", "qam"}) {
    auto agent = make_agent(small_config(kind), 2, 1);
    QwmPolicy policy(*agent, search, world, 1);
    const auto actions = policy.act(torch::randn({3, 2}), ActMode::Sample);
    EXPECT_EQ(actions.sizes(), (torch::IntArrayRef{3, 1})) << kind;
    EXPECT_LE(actions.abs().max().item<float>(), 1.f) << kind;
  }
}

// The planner's keys: a bad value or a setting only the tree has is a one-line error naming it.
TEST(Baselines, BadPlannerSettingsNameTheKey) {
  for (const std::vector<std::string>& overrides :
       {std::vector<std::string>{"search.planner=beam"}, {"search.planner=mppi", "search.budget_ms=5"},
        {"search.planner=mppi", "search.margin=1"}, {"search.mppi.horizon=0"}, {"search.mppi.temperature=-1"},
        {"search.planner=mppi", "search.mppi.samples=8", "search.mppi.policy_samples=8"},
        {"search.planner=mppi", "search.mppi.min_std=0.5", "search.mppi.max_std=0.1"},
        {"search.planner=gumbel", "search.budget_ms=5"}, {"search.gumbel.simulations=0"},
        {"search.planner=gumbel", "search.gumbel.root_samples=4", "search.gumbel.policy_samples=5"}}) {
    const auto message = test_util::error_of<config::ConfigError>([&] { load_run_config({}, overrides); });
    const auto& last = overrides.back();
    const auto key = last.substr(last.rfind('.') + 1, last.find('=') - last.rfind('.') - 1);
    EXPECT_NE(message.find(key), std::string::npos) << last << ": " << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << last << ": " << message;
  }
}

// Every new key's bad value is a one-line error that names it.
TEST(Baselines, BadValuesOfTheirKeysNameTheKey) {
  for (const std::string override :
       {"idql.samples=0", "idql.expectile=1.5", "fql.alpha=-1", "fql.normalize_q=maybe", "fql.policy.hidden_sizes=[0]",
        "fql.policy.activation=softplus", "awr.beta=0", "awr.max_weight=-2", "awr.expectile=0.2",
        "value.hidden_sizes=[-4]", "value.layer_norm=3", "dsrl.noise_scale=0", "qsm.beta=-3", "qsm.bc_weight=x", "qam.beta=-1", "qam.grad_clip=-0.5",
        "agent=iql"}) {
    const auto message = test_util::error_of<config::ConfigError>([&] { load_run_config({}, {override}); });
    const auto key = override.substr(0, override.find('='));
    EXPECT_NE(message.find(key), std::string::npos) << override << ": " << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << override << ": " << message;
  }
}

// A short training with 20 expert demos of the reach toy (tdmpc2 and ezv2 included): each method ends at >= 85 % success and
// >= 20 points above its untrained policy (measured: idql 0.17 -> 1.0, fql 0.33 -> 0.9,
// awr 0.5 -> 1.0, dsrl -> 0.9, qam 0.67 -> 0.93; an untrained policy that keeps pushing one way
// often reaches this toy's goal).
class BaselineTraining : public ::testing::TestWithParam<std::string> {};

TEST_P(BaselineTraining, LearnsTheReachToy) {
  auto config = small_config(GetParam());
  double before = 0;
  {
    auto agent = make_agent(config, 2, 1);
    auto untrained = make_policy(config, *agent, 2, 1);
    EvalOptions eval;
    eval.episodes = 30;
    before = evaluate(*untrained, [] { return make_task_env("reach1d", 30); }, {}, eval).success_rate;
  }
  config.name = "baseline_" + GetParam();
  config.runs_dir = ::testing::TempDir() + "qwm_runs";
  fs::remove_all(fs::path(config.runs_dir) / config.name);
  TrainOptions options;
  const auto demos = reach_expert_demos(20, 100);
  options.demos = demos.transitions;
  options.demo_lengths = demos.episode_lengths;  // tdmpc2 and ezv2 learn from windows of them
  const auto summary = train(config, options);
  ASSERT_TRUE(summary.last_eval.has_value());
  EXPECT_GE(summary.last_eval->success_rate, std::max(0.85, before + 0.2))
      << GetParam() << ": success " << before << " untrained";
}

INSTANTIATE_TEST_SUITE_P(EveryBaseline, BaselineTraining,
                         ::testing::Values("idql", "fql", "awr", "dsrl", "qsm", "qam", "tdmpc2", "ezv2"));

}  // namespace
}  // namespace qwm
