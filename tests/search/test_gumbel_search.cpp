// EfficientZero V2's sampled Gumbel search (search/gumbel_search.h) on toys whose answer is known
// by hand: the best arm of a reward bandit, the value an arm's first simulation backs up, the
// widened root samples, roots searched together as they are searched alone, collecting without
// noise, what a state value and a reward of the predicted state save, and EfficientZero V2's
// improved policy.
#include <gtest/gtest.h>

#include <torch/torch.h>

#include <stdexcept>
#include <vector>

#include "search/gumbel_search.h"
#include "toy_models.h"

namespace qwm::search {
namespace {

using toy::kDim;

// r(s, a) = -|a - target|^2 whatever the state.
struct QuadraticReward : RewardModel {
  std::vector<double> target{0.5, -0.3};
  torch::Tensor reward(const State&, const torch::Tensor& a) override {
    return -(a - torch::tensor(target, a.options())).pow(2).sum(1);
  }
};

// The root arms are these table rows, in order (policy_samples = m: none widened).
toy::TableSampler table_of_arms() {
  toy::TableSampler sampler;
  sampler.table = {{-0.9, 0.9}, {0.4, -0.2}, {0.1, 0.1}, {0.5, -0.3}, {-0.2, -0.6}, {0.8, 0.0}};
  return sampler;
}

GumbelParams params_for(int64_t arms) {
  GumbelParams p;
  p.root_samples = arms;
  p.policy_samples = arms;
  p.simulations = 16;
  return p;
}

// Discount 0: every simulation of an arm returns r(s, a), so halving keeps the best reward:
// arm 3 = (0.5, -0.3), the target itself.
TEST(GumbelSearch, PicksTheBestArmOfARewardBandit) {
  auto sampler = table_of_arms();
  toy::LinearWorldModel world;
  toy::GoalValue critic;
  QuadraticReward reward;
  auto params = params_for(6);
  params.discount = 0;
  GumbelPlanner planner(params, {&sampler, &world, &critic, &reward});
  auto generator = toy::make_generator(0);
  const auto result = planner.plan(State(toy::root_states(2)), generator, {});
  EXPECT_TRUE(torch::equal(result.index, torch::full({2}, 3, torch::kLong)));
  EXPECT_TRUE(torch::allclose(result.action[1], torch::tensor({0.5, -0.3}, toy::options())));
  // Every arm was simulated; the first arm's mean return is its reward, -(1.4^2 + 1.2^2).
  EXPECT_NEAR(result.q[0][0].item<double>(), -(1.4 * 1.4 + 1.2 * 1.2), 1e-9);
}

// An arm's first simulation evaluates it: r = 0, V(s + a) = -|s + a - g|^2, return gamma V. The
// first halving (6 arms, one simulation each) drops the 3 worst by that value, and they keep it
// as their q; the survivor is the arm whose next state is nearest the goal.
TEST(GumbelSearch, AFirstSimulationBacksUpTheDiscountedValueOfTheNextState) {
  auto sampler = table_of_arms();
  toy::LinearWorldModel world;
  toy::GoalValue critic;
  GumbelPlanner planner(params_for(6), {&sampler, &world, &critic, nullptr});
  auto generator = toy::make_generator(0);
  const auto s = toy::root_states(1);
  const auto result = planner.plan(State(s), generator, {});
  const auto g = torch::tensor(critic.goal, toy::options());
  const auto by_hand = 0.99 * -(s[0].unsqueeze(0) + result.candidates[0] - g).pow(2).sum(1);  // [m]
  const auto worst = std::get<1>(by_hand.sort()).narrow(0, 0, 3);
  for (int64_t i = 0; i < 3; ++i) {
    const int64_t j = worst[i].item<int64_t>();
    EXPECT_TRUE(std::isinf(result.scores[0][j].item<double>())) << "arm " << j;
    EXPECT_NEAR(result.q[0][j].item<double>(), by_hand[j].item<double>(), 1e-9) << "arm " << j;
  }
  EXPECT_EQ(result.index[0].item<int64_t>(), by_hand.argmax().item<int64_t>());
  // Each simulation evaluates one node, one world-model row: 6 x 1, then 3 x 1, then 2 x 3
  // (what is left of the 16).
  EXPECT_EQ(world.rows, 6 + 3 + 6);
}

// Arms past policy_samples are the draws spread `widen` times about their mean, clipped to [-1, 1].
TEST(GumbelSearch, WidensTheArmsPastThePolicySamples) {
  auto sampler = table_of_arms();
  toy::LinearWorldModel world;
  toy::GoalCritic critic;
  auto params = params_for(6);
  params.policy_samples = 2;
  params.widen = 3;
  GumbelPlanner planner(params, {&sampler, &world, &critic, nullptr});
  auto generator = toy::make_generator(0);
  const auto result = planner.plan(State(toy::root_states(1)), generator, {});
  std::vector<double> flat;
  for (const auto& row : sampler.table) flat.insert(flat.end(), row.begin(), row.end());
  const auto draws = torch::tensor(flat, toy::options()).view({6, kDim});
  const auto centre = draws.mean(0, true);
  const auto widened = (centre + 3 * (draws - centre)).clamp(-1, 1);
  EXPECT_TRUE(torch::allclose(result.candidates[0].narrow(0, 0, 2), draws.narrow(0, 0, 2)));
  EXPECT_TRUE(torch::allclose(result.candidates[0].narrow(0, 2, 4), widened.narrow(0, 2, 4)));
}

// Without Gumbel noise every root's search is its own: three roots together decide as each alone,
// subtrees included (the table sampler's children depend on the state).
TEST(GumbelSearch, RootsSearchedTogetherDecideAsEachAlone) {
  toy::TableSampler sampler;  // state-dependent candidates
  toy::LinearWorldModel world;
  toy::WavyCritic critic;
  toy::ToyReward reward;
  auto params = params_for(8);
  params.simulations = 40;
  GumbelPlanner planner(params, {&sampler, &world, &critic, &reward});
  auto generator = toy::make_generator(0);
  const auto roots = toy::root_states(3);
  const auto together = planner.plan(State(roots), generator, {});
  for (int64_t b = 0; b < 3; ++b) {
    const auto alone = planner.plan(State(roots.narrow(0, b, 1)), generator, {});
    EXPECT_EQ(alone.index[0].item<int64_t>(), together.index[b].item<int64_t>()) << "root " << b;
    EXPECT_TRUE(torch::allclose(alone.q[0], together.q[b])) << "root " << b;
  }
}

// Collecting draws Gumbel noise from the generator: the same seed decides the same; the anchor
// replaces arm 0.
TEST(GumbelSearch, ExploresWithSeededNoiseAndTakesTheAnchorAsArmZero) {
  toy::TableSampler sampler;
  toy::LinearWorldModel world;
  toy::GoalCritic critic;
  GumbelPlanner planner(params_for(8), {&sampler, &world, &critic, nullptr});
  const auto roots = State(toy::root_states(4));
  PlanContext explore;
  explore.explore = true;
  auto g1 = toy::make_generator(5), g2 = toy::make_generator(5);
  EXPECT_TRUE(torch::equal(planner.plan(roots, g1, explore).action, planner.plan(roots, g2, explore).action));
  PlanContext anchored;
  anchored.anchor = torch::full({4, kDim}, 0.25, toy::options());
  const auto result = planner.plan(roots, g1, anchored);
  EXPECT_TRUE(torch::equal(result.candidates.select(1, 0), anchored.anchor));
  EXPECT_THROW(GumbelPlanner(GumbelParams{0}, {&sampler, &world, &critic, nullptr}), std::invalid_argument);
}

// EZ-V2 draws no Gumbel noise for continuous actions (params.noise = false): collecting then decides
// as evaluating does. The visits add up to the budget: 8 arms x 1, 4 x 1, 2 x 2 = 16.
TEST(GumbelSearch, WithoutNoiseCollectingDecidesAsEvaluating) {
  toy::TableSampler sampler;
  toy::LinearWorldModel world;
  toy::GoalCritic critic;
  auto params = params_for(8);
  params.noise = false;
  GumbelPlanner planner(params, {&sampler, &world, &critic, nullptr});
  const auto roots = State(toy::root_states(4));
  PlanContext explore;
  explore.explore = true;
  auto g1 = toy::make_generator(5), g2 = toy::make_generator(6);
  const auto collected = planner.plan(roots, g1, explore), evaluated = planner.plan(roots, g2, {});
  EXPECT_TRUE(torch::equal(collected.action, evaluated.action));
  EXPECT_TRUE(torch::equal(collected.scores, evaluated.scores));
  EXPECT_TRUE(torch::equal(collected.visits.sum(1), torch::full({4}, 16, torch::kLong)));
  EXPECT_TRUE(torch::equal(collected.visits.gather(1, collected.index.unsqueeze(1)).squeeze(1), std::get<0>(collected.visits.max(1))));
}

// r = -|s' - g|^2 read off the world model's next state; reward(s, a) would step again and must
// not be called.
struct NextStateReward : RewardModel {
  std::vector<double> goal{0.2, 0.1};
  torch::Tensor reward(const State&, const torch::Tensor&) override { throw std::logic_error("stepped again"); }
  torch::Tensor reward_given_next(const State&, const torch::Tensor&, const State& next) override {
    return -(toy::effective(next) - torch::tensor(goal, toy::options())).pow(2).sum(1);
  }
};

// The same reward from s + a, which is the deterministic LinearWorldModel's s'.
struct SumReward : RewardModel {
  std::vector<double> goal{0.2, 0.1};
  torch::Tensor reward(const State& s, const torch::Tensor& a) override {
    return -(toy::effective(s) + a - torch::tensor(goal, toy::options())).pow(2).sum(1);
  }
};

// A state value reads no action, so no policy draw is made for it: the same decisions, with one
// sampler call fewer per call of simulate (6 arms and 16 simulations: 6 x 1, 3 x 1, then 2 x 3,
// so 5 calls). A reward read off the predicted state is read from the s' just computed.
TEST(GumbelSearch, AStateValueCostsNoPolicyDrawAndAPredictedStateRewardNoSecondStep) {
  toy::TableSampler drawing_sampler, sampler;  // state-dependent candidates: the subtrees differ by arm
  toy::LinearWorldModel world;
  toy::GoalValue drawing, value;
  drawing.reads = true;
  SumReward sum_reward;
  NextStateReward next_reward;
  const auto params = params_for(6);
  GumbelPlanner with_draws(params, {&drawing_sampler, &world, &drawing, &sum_reward});
  GumbelPlanner without(params, {&sampler, &world, &value, &next_reward});
  auto generator = toy::make_generator(0);
  const auto roots = State(toy::root_states(3));
  const auto a = with_draws.plan(roots, generator, {}), b = without.plan(roots, generator, {});
  EXPECT_TRUE(torch::equal(a.index, b.index));
  EXPECT_TRUE(torch::allclose(a.q, b.q, 1e-12, 1e-12));
  EXPECT_TRUE(torch::equal(a.visits, b.visits));
  EXPECT_EQ(drawing_sampler.calls - sampler.calls, 5);
}

// q = [0, 1, 0.4] with visits [1, 3, 0]: the unvisited arm is completed by the visited mean 0.5,
// sigma = (50 + 3) 0.1 [0, 1, 0.5] = [0, 5.3, 2.65], then a softmax. Q is not rescaled: nearly
// equal values give nearly equal weights (sigma 5.1 x [0.2, 0.201]).
TEST(GumbelSearch, ImprovedPolicyByHand) {
  const auto pi = improved_policy(torch::tensor({{0.0, 1.0, 0.4}}), torch::tensor({{1, 3, 0}}), 50, 0.1);
  const auto expected = torch::softmax(torch::tensor({{0.0, 5.3, 2.65}}), 1);
  EXPECT_TRUE(torch::allclose(pi, expected, 1e-6, 1e-9)) << pi;
  const auto close = improved_policy(torch::tensor({{0.2, 0.201}}), torch::tensor({{1, 1}}), 50, 0.1);
  EXPECT_TRUE(torch::allclose(close, torch::softmax(torch::tensor({{1.02, 1.0251}}), 1), 1e-5, 1e-9)) << close;
}

}  // namespace
}  // namespace qwm::search
