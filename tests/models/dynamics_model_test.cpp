// The residual dynamics model: fits a known linear system; ensemble / Gaussian sampling semantics.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/dynamics_model.h"

namespace qwm::models {
namespace {

// s' = s + s M + a N + c with fixed M [3, 3], N [2, 3], c [3].
struct LinearSystem {
  torch::Tensor M = torch::tensor({{0.1f, -0.2f, 0.0f}, {0.05f, 0.0f, 0.3f}, {0.0f, 0.1f, -0.1f}});
  torch::Tensor N = torch::tensor({{0.5f, 0.0f, -0.3f}, {0.0f, 0.4f, 0.2f}});
  torch::Tensor c = torch::tensor({0.02f, -0.01f, 0.03f});
  torch::Tensor next(const torch::Tensor& s, const torch::Tensor& a) const {
    return s + torch::matmul(s, M) + torch::matmul(a, N) + c;
  }
};

DynamicsModelOptions small_dynamics() {
  DynamicsModelOptions o;
  o.state_dim = 3;
  o.action_dim = 2;
  o.hidden_sizes = {64, 64};
  return o;
}

TEST(DynamicsModel, FitsAKnownLinearSystem) {
  torch::manual_seed(20);
  const LinearSystem system;
  DynamicsModel model(small_dynamics());
  EXPECT_TRUE(model->is_deterministic());
  const torch::Tensor s = torch::randn({4096, 3}) * 2 + 1;
  const torch::Tensor a = torch::rand({4096, 2}) * 2 - 1;
  const torch::Tensor s_next = system.next(s, a);
  model->set_normalization_from_transitions(s, a, s_next);
  EXPECT_TRUE(torch::allclose(model->s_mean(), s.mean(0)));
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(3e-3));
  for (int step = 0; step < 400; ++step) {
    const torch::Tensor index = torch::randint(0, 4096, {256}, torch::kLong);
    optimizer.zero_grad();
    const torch::Tensor loss =
        model->loss(s.index_select(0, index), a.index_select(0, index), s_next.index_select(0, index));
    loss.backward();
    optimizer.step();
  }
  torch::NoGradGuard no_grad;
  const torch::Tensor s_test = torch::randn({512, 3}) * 2 + 1;
  const torch::Tensor a_test = torch::rand({512, 2}) * 2 - 1;
  const torch::Tensor truth = system.next(s_test, a_test);
  const torch::Tensor predicted = model->predict(s_test, a_test);
  ASSERT_EQ(predicted.sizes(), truth.sizes());
  // Relative error of the predicted delta (the part the network learns).
  const double delta_error =
      ((predicted - truth).norm() / (truth - s_test).norm()).item<double>();
  EXPECT_LT(delta_error, 0.05);
  // A deterministic model's K samples are K copies of the prediction.
  const torch::Tensor samples = model->sample(s_test.narrow(0, 0, 4), a_test.narrow(0, 0, 4), 3);
  ASSERT_EQ(samples.sizes(), (std::vector<int64_t>{4, 3, 3}));
  EXPECT_TRUE(torch::allclose(samples.select(1, 2), predicted.narrow(0, 0, 4)));
}

TEST(DynamicsModel, EnsembleSampleKUsesMemberKModM) {
  torch::manual_seed(21);
  DynamicsModelOptions o = small_dynamics();
  o.ensemble_size = 3;
  DynamicsModel model(o);
  EXPECT_FALSE(model->is_deterministic());
  torch::NoGradGuard no_grad;
  const torch::Tensor s = torch::randn({5, 3}), a = torch::randn({5, 2});
  const torch::Tensor members = model->predict_members(s, a);   // [3, 5, 3]
  const torch::Tensor samples = model->sample(s, a, 7);          // [5, 7, 3]
  ASSERT_EQ(samples.sizes(), (std::vector<int64_t>{5, 7, 3}));
  for (int64_t k = 0; k < 7; ++k)
    EXPECT_TRUE(torch::allclose(samples.select(1, k), members[k % 3])) << "sample " << k;
  EXPECT_TRUE(torch::allclose(model->predict(s, a), members.mean(0)));
  EXPECT_FALSE(torch::allclose(members[0], members[1]));
}

TEST(DynamicsModel, GaussianHeadLearnsTheNoiseLevel) {
  torch::manual_seed(22);
  DynamicsModelOptions o = small_dynamics();
  o.gaussian = true;
  o.hidden_sizes = {32, 32};
  DynamicsModel model(o);
  EXPECT_FALSE(model->is_deterministic());
  // s' = s + a-dependent delta + noise of std 0.1 in every dimension; stats fixed by hand so the
  // normalised noise std is 0.1 / 0.5 = 0.2.
  model->set_normalization(torch::zeros({3}), torch::ones({3}), torch::zeros({2}), torch::ones({2}),
                           torch::zeros({3}), torch::full({3}, 0.5));
  torch::optim::Adam optimizer(model->parameters(), torch::optim::AdamOptions(3e-3));
  const torch::Tensor N = LinearSystem().N;
  for (int step = 0; step < 400; ++step) {
    const torch::Tensor s = torch::randn({256, 3}), a = torch::rand({256, 2}) * 2 - 1;
    const torch::Tensor s_next = s + torch::matmul(a, N) + 0.1 * torch::randn({256, 3});
    optimizer.zero_grad();
    model->loss(s, a, s_next).backward();
    optimizer.step();
  }
  torch::NoGradGuard no_grad;
  const torch::Tensor s = torch::zeros({1, 3}), a = torch::full({1, 2}, 0.5);
  const torch::Tensor samples = model->sample(s, a, 4000).view({4000, 3});
  const torch::Tensor spread = samples.std(0);
  for (int64_t d = 0; d < 3; ++d) EXPECT_NEAR(spread[d].item<double>(), 0.1, 0.03) << "dim " << d;
  const torch::Tensor expected_mean = torch::matmul(a, N).view({3});
  EXPECT_TRUE(torch::allclose(samples.mean(0), expected_mean, 0.0, 0.05));
}

TEST(DynamicsModel, NormalizationRejectsBadStatistics) {
  DynamicsModel model(small_dynamics());
  EXPECT_THROW(model->set_normalization(torch::zeros({4}), torch::ones({3}), torch::zeros({2}),
                                        torch::ones({2}), torch::zeros({3}), torch::ones({3})),
               std::invalid_argument);
  EXPECT_THROW(model->set_normalization(torch::zeros({3}), torch::full({3}, NAN), torch::zeros({2}),
                                        torch::ones({2}), torch::zeros({3}), torch::ones({3})),
               std::invalid_argument);
  // Zero stds (constant dimensions) are floored at min_std.
  model->set_normalization(torch::zeros({3}), torch::zeros({3}), torch::zeros({2}), torch::ones({2}),
                           torch::zeros({3}), torch::ones({3}));
  EXPECT_TRUE(torch::allclose(model->s_std(), torch::full({3}, 1e-4)));
}

}  // namespace
}  // namespace qwm::models
