// Sequential halving with Gumbel noise (search/sequential_halving.h) on bandits whose values are
// known: the schedule of visits by hand, the best arm found, and the Gumbel-max draw.
#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <cmath>
#include <vector>

#include "search/sequential_halving.h"

namespace qwm::search {
namespace {

auto doubles() { return torch::TensorOptions().dtype(torch::kDouble); }

// A bandit whose arm i of every root pays values[i] (+ noise from the generator when noisy).
struct Bandit {
  torch::Tensor values;  // [m]
  double noise = 0;
  at::Generator generator = at::detail::createCPUGenerator(7);
  int64_t calls = 0;
  torch::Tensor operator()(const torch::Tensor& arms) {
    ++calls;
    auto v = values.index_select(0, arms.flatten()).view(arms.sizes());
    if (noise > 0) v = v + noise * torch::randn(arms.sizes(), generator, doubles());
    return v;
  }
};

TEST(SequentialHalving, PicksTheBestArmOfAKnownBanditWithTheScheduleByHand) {
  // 16 arms, 32 simulations: 4 phases. 16 arms x 1, 8 x 1, 4 x 2, then the last 2 share what is
  // left (32 - 32 = 0): 1 each, at least.
  std::vector<double> values(16);
  for (int i = 0; i < 16; ++i) values[i] = std::sin(1.7 * i);  // best: arm 12 (1.000), then 1 (0.992)
  Bandit bandit{torch::tensor(values, doubles())};
  const auto flat = torch::zeros({3, 16}, doubles());
  const auto r = sequential_halving(flat, flat, std::ref(bandit), {});
  EXPECT_TRUE(torch::equal(r.chosen, torch::full({3}, 12, torch::kLong)));
  EXPECT_EQ(bandit.calls, 1 + 1 + 2 + 1);
  // Visits: every arm 1; the best 8 by value 2; the best 4: 4; the best 2: 5.
  const auto visits = r.visits[0];
  EXPECT_EQ(visits.sum().item<int64_t>(), 16 + 8 + 8 + 2);
  EXPECT_EQ(visits[12].item<int64_t>(), 5);
  EXPECT_EQ(visits[1].item<int64_t>(), 5);
  EXPECT_EQ((visits == 1).sum().item<int64_t>(), 8);
  EXPECT_TRUE(torch::allclose(r.q[0], torch::tensor(values, doubles())));
  EXPECT_EQ(torch::isinf(r.score[0]).sum().item<int64_t>(), 15);  // the last halving leaves the winner alone
}

TEST(SequentialHalving, ALargerBudgetIsSpentExactlyAndFindsTheBestArmThroughNoise) {
  std::vector<double> values{0.1, 0.5, 0.3, 0.9, 0.2, 0.6, 0.0, 0.4};
  Bandit bandit{torch::tensor(values, doubles()), 0.3};
  const auto flat = torch::zeros({64, 8}, doubles());
  SequentialHalvingParams params;
  params.simulations = 200;
  const auto r = sequential_halving(flat, flat, std::ref(bandit), params);
  // 3 phases: 8 x 8, 4 x 16, then (200 - 128) / 2 = 36 each for the last 2: 200 in all.
  EXPECT_TRUE(torch::equal(r.visits.sum(1), torch::full({64}, 200, torch::kLong)));
  const double best_rate = (r.chosen == 3).to(torch::kDouble).mean().item<double>();
  EXPECT_GE(best_rate, 0.9) << "noise 0.3 against a gap of 0.3 to the second arm";
}

TEST(SequentialHalving, WithoutValuesTheGumbelMaxDrawFollowsTheSoftmaxOfTheLogits) {
  // All values 0: the choice is argmax(g + logits), a draw from softmax(logits).
  Bandit bandit{torch::zeros({4}, doubles())};
  const auto logits = torch::log(torch::tensor({0.1, 0.2, 0.3, 0.4}, doubles())).unsqueeze(0).expand({20000, 4}).contiguous();
  auto generator = at::detail::createCPUGenerator(3);
  const auto gumbel = gumbel_noise({20000, 4}, doubles(), generator);
  const auto r = sequential_halving(logits, gumbel, std::ref(bandit), {});
  for (int64_t arm = 0; arm < 4; ++arm) {
    const double share = (r.chosen == arm).to(torch::kDouble).mean().item<double>();
    EXPECT_NEAR(share, 0.1 * (arm + 1), 0.015) << "arm " << arm;
  }
}

TEST(SequentialHalving, OneArmAndBadInputs) {
  Bandit bandit{torch::tensor({0.5}, doubles())};
  const auto one = torch::zeros({2, 1}, doubles());
  const auto r = sequential_halving(one, one, std::ref(bandit), {});
  EXPECT_TRUE(torch::equal(r.chosen, torch::zeros({2}, torch::kLong)));
  EXPECT_EQ(r.visits[0][0].item<int64_t>(), 32);
  EXPECT_THROW(sequential_halving(one, torch::zeros({2, 2}, doubles()), std::ref(bandit), {}), std::invalid_argument);
  SequentialHalvingParams bad;
  bad.simulations = 0;
  EXPECT_THROW(sequential_halving(one, one, std::ref(bandit), bad), std::invalid_argument);
  auto wrong = [](const torch::Tensor& arms) { return torch::zeros({arms.size(0)}, doubles()); };
  EXPECT_THROW(sequential_halving(torch::zeros({2, 4}, doubles()), torch::zeros({2, 4}, doubles()), wrong, {}),
               std::runtime_error);
}

}  // namespace
}  // namespace qwm::search
