// Flow-matching base policy: learns a two-mode distribution, Euler sampler, EMA copy.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/flow_policy.h"

namespace qwm::models {
namespace {

FlowPolicyOptions small_flow() {
  FlowPolicyOptions o;
  o.state_dim = 2;
  o.action_dim = 2;
  o.time_embedding_dim = 16;
  o.blocks = 2;
  o.width = 64;
  return o;
}

TEST(FlowPolicy, LearnsBothModesOfATwoModeDataset) {
  torch::manual_seed(10);
  FlowPolicy policy(small_flow());
  torch::optim::Adam optimizer(policy->parameters(), torch::optim::AdamOptions(3e-3));
  at::Generator generator = at::detail::createCPUGenerator(11);
  const torch::Tensor centres = torch::tensor({{0.6f, 0.6f}, {-0.6f, -0.6f}});
  for (int step = 0; step < 300; ++step) {
    const torch::Tensor mode = torch::randint(0, 2, {128}, generator, torch::kLong);
    const torch::Tensor a = centres.index_select(0, mode) + 0.05 * torch::randn({128, 2}, generator);
    const torch::Tensor s = torch::zeros({128, 2});
    optimizer.zero_grad();
    const torch::Tensor loss = policy->bc_loss(s, a, generator);
    loss.backward();
    optimizer.step();
  }
  torch::NoGradGuard no_grad;
  const torch::Tensor samples = policy->sample(torch::zeros({1, 2}), 2000, generator).view({-1, 2});
  EXPECT_LE(samples.abs().max().item<double>(), 1.0);
  const torch::Tensor to_first = (samples - centres[0]).norm(2, -1);
  const torch::Tensor to_second = (samples - centres[1]).norm(2, -1);
  const double first = (to_first < 0.3).to(torch::kDouble).mean().item<double>();
  const double second = (to_second < 0.3).to(torch::kDouble).mean().item<double>();
  EXPECT_GT(first, 0.3) << "share near (0.6, 0.6)";
  EXPECT_GT(second, 0.3) << "share near (-0.6, -0.6)";
  EXPECT_GT(first + second, 0.85) << "most samples sit on a mode";
}

TEST(FlowPolicy, FastSamplerEqualsPlainEulerIntegrationOfTheVelocity) {
  torch::manual_seed(12);
  FlowPolicyOptions o = small_flow();
  o.sampling_steps = 4;
  o.action_clip = 100.0;   // no clipping, so the integral is compared exactly
  FlowPolicy policy(o);
  torch::NoGradGuard no_grad;
  const torch::Tensor s = torch::randn({3, 2});
  const torch::Tensor noise = torch::randn({3, 5, 2});
  const torch::Tensor fast = policy->sample_from_noise(s, noise);
  torch::Tensor x = noise.reshape({15, 2});
  const torch::Tensor s_rep = s.unsqueeze(1).expand({3, 5, 2}).reshape({15, 2});
  for (int step = 0; step < 4; ++step)
    x = x + 0.25 * policy->velocity(s_rep, x, torch::full({15}, step * 0.25));
  EXPECT_TRUE(torch::allclose(fast, x.view({3, 5, 2}), 1e-4, 1e-5));
  // And the default clip bounds samples to [-1, 1].
  FlowPolicy clipped(small_flow());
  EXPECT_LE(clipped->sample_from_noise(s, noise * 50).abs().max().item<double>(), 1.0);
}

// clip_each_step (QSM's sampler): every Euler step is clamped, which differs from one clamp at the
// end once an intermediate step leaves the box.
TEST(FlowPolicy, ClipEachStepClampsEveryEulerStep) {
  torch::manual_seed(13);
  FlowPolicyOptions o = small_flow();
  o.sampling_steps = 4;
  o.action_clip = 0.3;
  o.clip_each_step = true;
  FlowPolicy policy(o);
  torch::NoGradGuard no_grad;
  const torch::Tensor s = torch::randn({3, 2});
  const torch::Tensor noise = torch::randn({3, 1, 2});
  torch::Tensor x = noise.reshape({3, 2});
  for (int step = 0; step < 4; ++step)
    x = (x + 0.25 * policy->velocity(s, x, torch::full({3}, step * 0.25))).clamp(-0.3, 0.3);
  const torch::Tensor each = policy->sample_from_noise(s, noise);
  EXPECT_TRUE(torch::allclose(each, x.view({3, 1, 2}), 1e-4, 1e-5));
  o.clip_each_step = false;
  FlowPolicy at_end(o);
  polyak_update(*at_end, *policy, 1.0);  // the same weights
  EXPECT_FALSE(torch::allclose(at_end->sample_from_noise(s, noise), each, 1e-4, 1e-5));
}

TEST(FlowPolicy, EmaCopyIsDeepAndMovesByTheRate) {
  torch::manual_seed(13);
  FlowPolicy online(small_flow());
  FlowPolicy ema = online->clone_ema();
  const auto online_params = online->parameters();
  const auto ema_params = ema->parameters();
  ASSERT_EQ(online_params.size(), ema_params.size());
  std::vector<torch::Tensor> before;
  for (const auto& p : ema_params) before.push_back(p.detach().clone());
  {
    torch::NoGradGuard no_grad;
    for (auto& p : online->parameters()) p.add_(1.0);
  }
  ema_update(ema, online, 0.1);
  for (size_t i = 0; i < ema_params.size(); ++i) {
    EXPECT_NE(ema_params[i].data_ptr(), online_params[i].data_ptr());
    // ema = 0.9 * old + 0.1 * (old + 1) = old + 0.1
    EXPECT_TRUE(torch::allclose(ema_params[i], before[i] + 0.1, 1e-5, 1e-6)) << i;
  }
}

}  // namespace
}  // namespace qwm::models
