// Gaussian actor and edit policy: densities against numerical integration and sample histograms.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "models/edit_policy.h"
#include "models/gaussian_actor.h"

namespace qwm::models {
namespace {

// Makes the last Linear of `module` output the constant `bias` (weights zeroed): a policy with a
// known, state-independent distribution.
void set_constant_output(torch::nn::Module& module, const std::string& last_linear,
                         const std::vector<float>& bias) {
  torch::NoGradGuard no_grad;
  auto params = module.named_parameters();
  params[last_linear + ".weight"].zero_();
  params[last_linear + ".bias"].copy_(torch::tensor(bias));
}

// Trapezoid rule of exp(log_density) over a 1-D grid.
double integrate(const torch::Tensor& grid, const torch::Tensor& log_density) {
  return torch::trapezoid(torch::exp(log_density), grid).item<double>();
}

TEST(TanhJacobian, StableFormMatchesTheDirectFormula) {
  const torch::Tensor u = torch::linspace(-5, 5, 101, torch::kDouble);
  const torch::Tensor direct = torch::log(1 - torch::tanh(u).square());
  EXPECT_TRUE(torch::allclose(log_tanh_jacobian(u), direct, 1e-9, 1e-9));
  // And it stays finite where the direct formula underflows.
  EXPECT_TRUE(torch::isfinite(log_tanh_jacobian(torch::tensor({30.0, -30.0}))).all().item<bool>());
}

TEST(GaussianActor, LogProbIsADensityThatMatchesSamples1D) {
  torch::manual_seed(4);
  GaussianActorOptions o;
  o.state_dim = 2;
  o.action_dim = 1;
  o.hidden_sizes = {8, 8};
  GaussianActor actor(o);
  set_constant_output(*actor, "trunk.linear2", {0.4f, -0.7f});   // mean 0.4, log_std -0.7
  const torch::Tensor s = torch::randn({1, 2});

  // The density of tanh(N(0.4, e^-0.7)) integrates to 1 over (-1, 1).
  const torch::Tensor grid = torch::linspace(-0.999999, 0.999999, 200001);
  const torch::Tensor log_density = actor->log_prob(s, grid.view({1, -1, 1})).view({-1});
  EXPECT_NEAR(integrate(grid, log_density), 1.0, 1e-3);

  // Probability of intervals: histogram of samples vs integral of the density.
  at::Generator generator = at::detail::createCPUGenerator(7);
  const ActionSample sample = actor->sample(s, 200000, generator);
  ASSERT_EQ(sample.actions.sizes(), (std::vector<int64_t>{1, 200000, 1}));
  const torch::Tensor actions = sample.actions.view({-1});
  for (const auto& [low, high] : std::vector<std::pair<double, double>>{
           {-0.9, -0.5}, {-0.2, 0.2}, {0.3, 0.6}, {0.6, 0.95}}) {
    const double empirical = ((actions >= low) & (actions < high)).to(torch::kDouble).mean().item<double>();
    const torch::Tensor inside = (grid >= low) & (grid < high);
    const double expected = integrate(grid.masked_select(inside), log_density.masked_select(inside));
    EXPECT_NEAR(empirical, expected, 0.005) << "[" << low << ", " << high << ")";
  }
  // The log-prob returned with the samples is the density at those samples.
  const torch::Tensor again = actor->log_prob(s, sample.actions.narrow(1, 0, 1000));
  EXPECT_TRUE(torch::allclose(again, sample.log_prob.narrow(1, 0, 1000), 1e-3, 1e-3));
}

TEST(GaussianActor, SamplesAreReparameterisedAndModeIsTanhMean) {
  torch::manual_seed(5);
  GaussianActorOptions o;
  o.state_dim = 3;
  o.action_dim = 2;
  o.hidden_sizes = {16};
  GaussianActor actor(o);
  const torch::Tensor s = torch::randn({4, 3});
  const ActionSample sample = actor->sample(s, 5);
  ASSERT_EQ(sample.actions.sizes(), (std::vector<int64_t>{4, 5, 2}));
  ASSERT_EQ(sample.log_prob.sizes(), (std::vector<int64_t>{4, 5}));
  EXPECT_TRUE((sample.actions.abs() < 1).all().item<bool>());
  (sample.actions.sum() + sample.log_prob.sum()).backward();
  for (const auto& p : actor->parameters()) {
    ASSERT_TRUE(p.grad().defined());
  }
  EXPECT_GT(actor->parameters().front().grad().abs().sum().item<double>(), 0.0);
  const GaussianParams params = actor->forward(s);
  EXPECT_TRUE(torch::allclose(actor->mode(s), torch::tanh(params.mean)));
  EXPECT_TRUE((params.log_std >= o.log_std_min).all().item<bool>());
  EXPECT_TRUE((params.log_std <= o.log_std_max).all().item<bool>());
}

TEST(EditPolicy, EditsStayWithinBetaOfTheBase) {
  torch::manual_seed(6);
  EditPolicyOptions o;
  o.state_dim = 4;
  o.action_dim = 3;
  o.hidden_sizes = {16, 16};
  EditPolicy policy(o);
  const torch::Tensor s = torch::randn({64, 4});
  const torch::Tensor base = torch::rand({64, 8, 3}) * 2 - 1;   // 8 base actions per state
  const EditSample edit = policy->edit(s, base);
  ASSERT_EQ(edit.edited.sizes(), base.sizes());
  ASSERT_EQ(edit.log_prob.sizes(), (std::vector<int64_t>{64, 8}));
  EXPECT_LE((edit.edited - base).abs().max().item<double>(), o.beta + 1e-6);
  EXPECT_LE(edit.edited.abs().max().item<double>(), 1.0);
  EXPECT_GT((edit.edited - base).abs().max().item<double>(), 0.0);
  const torch::Tensor deterministic = policy->deterministic_edit(s, base.select(1, 0));
  EXPECT_LE((deterministic - base.select(1, 0)).abs().max().item<double>(), o.beta + 1e-6);
}

TEST(EditPolicy, LogProbIncludesTheBetaScaling1D) {
  torch::manual_seed(8);
  EditPolicyOptions o;
  o.state_dim = 2;
  o.action_dim = 1;
  o.hidden_sizes = {8};
  o.beta = 0.1;
  o.clip_to_bounds = false;
  EditPolicy policy(o);
  set_constant_output(*policy, "trunk.linear1", {-0.3f, -0.2f});
  const torch::Tensor s = torch::randn({1, 2});
  const torch::Tensor base = torch::full({1, 1}, 0.25);
  // The edited action lives on (base - beta, base + beta); its density integrates to 1 there.
  const torch::Tensor grid = torch::linspace(0.25 - 0.1 * 0.999999, 0.25 + 0.1 * 0.999999, 200001);
  const int64_t points = grid.size(0);
  const torch::Tensor log_density =
      policy->log_prob(s, base.view({1, 1, 1}).expand({1, points, 1}), grid.view({1, -1, 1}))
          .view({-1});
  EXPECT_NEAR(integrate(grid, log_density), 1.0, 2e-3);
  // Histogram check on intervals.
  at::Generator generator = at::detail::createCPUGenerator(9);
  const EditSample edit = policy->edit(s, base.view({1, 1, 1}).expand({1, 100000, 1}), generator);
  const torch::Tensor edited = edit.edited.view({-1});
  for (const auto& [low, high] :
       std::vector<std::pair<double, double>>{{0.16, 0.2}, {0.2, 0.25}, {0.25, 0.3}}) {
    const double empirical = ((edited >= low) & (edited < high)).to(torch::kDouble).mean().item<double>();
    const torch::Tensor inside = (grid >= low) & (grid < high);
    const double expected = integrate(grid.masked_select(inside), log_density.masked_select(inside));
    EXPECT_NEAR(empirical, expected, 0.006) << "[" << low << ", " << high << ")";
  }
  // The sample's own log-prob agrees with log_prob() at the sample.
  const torch::Tensor again =
      policy->log_prob(s, base.view({1, 1, 1}).expand({1, 100, 1}), edit.edited.narrow(1, 0, 100));
  EXPECT_TRUE(torch::allclose(again, edit.log_prob.narrow(1, 0, 100), 1e-3, 1e-3));
}

}  // namespace
}  // namespace qwm::models
