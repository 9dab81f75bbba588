// Two-hot regression over symlog bins and SimNorm (models/two_hot.h), against values worked by hand.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <stdexcept>

#include "models/running_scale.h"
#include "models/two_hot.h"

namespace qwm::models {
namespace {

auto doubles() { return torch::TensorOptions().dtype(torch::kDouble); }

TEST(TwoHot, SymlogAndSymexpInvertEachOther) {
  const auto x = torch::tensor({-1000.0, -3.0, -0.5, 0.0, 0.25, 7.0, 20000.0}, doubles());
  EXPECT_TRUE(torch::allclose(symexp(symlog(x)), x, 1e-12, 1e-9));
  EXPECT_NEAR(symlog(torch::tensor({std::exp(2.0) - 1}, doubles())).item<double>(), 2.0, 1e-12);
  EXPECT_NEAR(symlog(torch::tensor({-(std::exp(1.0) - 1)}, doubles())).item<double>(), -1.0, 1e-12);
}

TEST(TwoHot, EncodesOntoTheTwoNeighbouringBinsByHand) {
  const TwoHot two_hot{5, -2, 2};  // bins at -2, -1, 0, 1, 2 in symlog space
  // symlog(e^0.25 - 1) = 0.25: a quarter of the way from bin 2 (0) to bin 3 (1).
  const auto code = two_hot.encode(torch::tensor({std::exp(0.25) - 1}, doubles()));
  EXPECT_TRUE(torch::allclose(code, torch::tensor({{0.0, 0.0, 0.75, 0.25, 0.0}}, doubles()), 0, 1e-12)) << code;
  // Beyond the range: all weight on the edge bin; on a bin: all of it there.
  const auto edges = two_hot.encode(torch::tensor({-1e6, 1e6, 0.0}, doubles()));
  EXPECT_TRUE(torch::allclose(edges, torch::tensor({{1.0, 0.0, 0.0, 0.0, 0.0}, {0.0, 0.0, 0.0, 0.0, 1.0}, {0.0, 0.0, 1.0, 0.0, 0.0}}, doubles())));
}

TEST(TwoHot, DecodingTheEncodingReturnsTheScalarWithinTheRange) {
  const TwoHot two_hot;  // TD-MPC2's 101 bins over [-10, 10]
  const auto x = torch::tensor({-5000.0, -12.5, -1.0, -0.01, 0.0, 0.3, 1.0, 42.0, 20000.0}, doubles());
  const auto code = two_hot.encode(x);
  EXPECT_TRUE(torch::allclose(code.sum(-1), torch::ones({9}, doubles())));
  EXPECT_TRUE(((code > 0).sum(-1) <= 2).all().item<bool>());
  // softmax(log p) = p, so decode(log encode(x)) = symexp(clamp(symlog x)) = x inside the range.
  EXPECT_TRUE(torch::allclose(two_hot.decode(code.log()), x, 1e-9, 1e-9));
  // Outside it the value saturates at symexp(10).
  const auto far = two_hot.decode(two_hot.encode(torch::tensor({1e6, -1e6}, doubles())).log());
  EXPECT_NEAR(far[0].item<double>(), std::expm1(10.0), 1e-6);
  EXPECT_NEAR(far[1].item<double>(), -std::expm1(10.0), 1e-6);
}

TEST(TwoHot, CrossEntropyIsSmallestAtTheTargetsCodeAndBatchesOverLeadingDims) {
  const TwoHot two_hot{5, -2, 2};
  const auto target = torch::tensor({{0.7, -3.0}, {0.0, 2.0}}, doubles());  // [2, 2]
  const auto at_target = two_hot.cross_entropy(two_hot.encode(target).clamp_min(1e-30).log(), target);
  // At p = code the cross-entropy is the code's entropy: 0 for a one-hot code.
  EXPECT_NEAR(at_target[1][0].item<double>(), 0.0, 1e-12);
  const auto uniform = two_hot.cross_entropy(torch::zeros({2, 2, 5}, doubles()), target);
  EXPECT_TRUE(torch::allclose(uniform, torch::full({2, 2}, std::log(5.0), doubles())));
  EXPECT_TRUE((at_target <= uniform + 1e-12).all().item<bool>());
  EXPECT_EQ(at_target.sizes(), (std::vector<int64_t>{2, 2}));
}

TEST(TwoHot, BadBinsAreErrors) {
  EXPECT_THROW((TwoHot{1, -1, 1}.validate()), std::invalid_argument);
  EXPECT_THROW((TwoHot{11, 1, 1}.validate()), std::invalid_argument);
  EXPECT_THROW((TwoHot{11, -1, std::nan("")}.validate()), std::invalid_argument);
  EXPECT_NO_THROW(TwoHot{}.validate());
}

TEST(SimNorm, EveryGroupIsASoftmaxThatSumsToOne) {
  const auto x = torch::randn({3, 4, 16}, doubles());
  const auto y = simnorm(x, 8);
  EXPECT_EQ(y.sizes(), x.sizes());
  EXPECT_TRUE(torch::allclose(y.view({3, 4, 2, 8}).sum(-1), torch::ones({3, 4, 2}, doubles())));
  EXPECT_TRUE((y > 0).all().item<bool>());
  EXPECT_TRUE(torch::allclose(y.narrow(-1, 8, 8), torch::softmax(x.narrow(-1, 8, 8), -1)));
  // A group of 1 is all ones; a group that does not divide the width is an error.
  EXPECT_TRUE(torch::equal(simnorm(x, 1), torch::ones_like(x)));
  EXPECT_THROW(simnorm(x, 5), std::invalid_argument);
}

TEST(RunningScale, MovesTowardsTheFiveToNinetyFivePercentileRangeNeverBelowOne) {
  // 0, 1, ..., 100: p5 = 5 and p95 = 95 exactly; a shuffled order changes nothing.
  const auto x = torch::randperm(101, torch::kDouble);
  EXPECT_DOUBLE_EQ(percentile(x, 5), 5.0);
  EXPECT_DOUBLE_EQ(percentile(x, 95), 95.0);
  EXPECT_DOUBLE_EQ(percentile(torch::tensor({0.0, 10.0}, doubles()), 25), 2.5);  // interpolated
  RunningScale scale(0.01);
  EXPECT_DOUBLE_EQ(scale.value(), 1.0);
  scale.update(x);
  EXPECT_NEAR(scale.value(), 1.0 + 0.01 * (90.0 - 1.0), 1e-12);
  EXPECT_TRUE(torch::allclose(scale(torch::tensor({1.89}, doubles())), torch::ones({1}, doubles())));
  // A range below 1 pulls towards 1, not below it.
  RunningScale small(0.5);
  small.update(torch::tensor({0.1, 0.2, 0.3}, doubles()));
  EXPECT_DOUBLE_EQ(small.value(), 1.0);
  EXPECT_THROW(small.set_value(0.5), std::invalid_argument);
  EXPECT_THROW(RunningScale(0.0), std::invalid_argument);
  EXPECT_THROW(percentile(torch::empty({0}), 50), std::invalid_argument);
}

}  // namespace
}  // namespace qwm::models
