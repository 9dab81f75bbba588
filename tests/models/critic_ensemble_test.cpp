// The stacked critic ensemble against E independent MLPs, target copies and Polyak averaging.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/critic_ensemble.h"
#include "models/module_utils.h"

namespace qwm::models {
namespace {

CriticEnsembleOptions small_critic(int64_t members = 4) {
  CriticEnsembleOptions o;
  o.state_dim = 5;
  o.action_dim = 3;
  o.ensemble_size = members;
  o.hidden_sizes = {32, 16};
  return o;
}

TEST(CriticEnsemble, EqualsLoopOverIndependentMlps) {
  torch::manual_seed(1);
  const CriticEnsembleOptions options = small_critic();
  CriticEnsemble critic(options);
  std::vector<MLP> members;
  for (int64_t e = 0; e < options.ensemble_size; ++e) {
    MLP mlp(options.stacked_options().member_options());
    // Non-trivial LayerNorm affine parameters, so that per-member gains are exercised.
    torch::NoGradGuard no_grad;
    for (auto& norm : mlp->norms()) {
      norm->weight.uniform_(0.5, 1.5);
      norm->bias.uniform_(-0.2, 0.2);
    }
    critic->set_member(e, mlp);
    members.push_back(mlp);
  }
  const torch::Tensor s = torch::randn({7, 5});
  const torch::Tensor a = torch::rand({7, 3}) * 2 - 1;
  const torch::Tensor q = critic->forward(s, a);
  ASSERT_EQ(q.sizes(), (std::vector<int64_t>{4, 7}));
  for (int64_t e = 0; e < options.ensemble_size; ++e) {
    const torch::Tensor expected = members[e]->forward(torch::cat({s, a}, -1)).squeeze(-1);
    EXPECT_TRUE(torch::allclose(q[e], expected, 1e-5, 1e-5)) << "member " << e;
  }
  EXPECT_TRUE(torch::allclose(critic->mean(s, a), q.mean(0)));

  // Inputs already stacked per member: member e scores its own batch e.
  const torch::Tensor s3 = torch::randn({4, 6, 5});
  const torch::Tensor a3 = torch::randn({4, 6, 3});
  const torch::Tensor q3 = critic->forward(s3, a3);
  ASSERT_EQ(q3.sizes(), (std::vector<int64_t>{4, 6}));
  for (int64_t e = 0; e < options.ensemble_size; ++e) {
    const torch::Tensor expected = members[e]->forward(torch::cat({s3[e], a3[e]}, -1)).squeeze(-1);
    EXPECT_TRUE(torch::allclose(q3[e], expected, 1e-5, 1e-5)) << "member " << e;
  }
  // member() copies the weights back out.
  const torch::Tensor copy_out = critic->member(2)->forward(torch::cat({s, a}, -1)).squeeze(-1);
  EXPECT_TRUE(torch::allclose(copy_out, q[2], 1e-5, 1e-5));
}

TEST(CriticEnsemble, MinOfRandomSubsetUsesOnlyTheDrawnMembers) {
  torch::manual_seed(2);
  CriticEnsemble critic(small_critic(10));
  const torch::Tensor s = torch::randn({9, 5});
  const torch::Tensor a = torch::randn({9, 3});
  const torch::Tensor all = critic->forward(s, a);
  at::Generator generator = at::detail::createCPUGenerator(123);
  at::Generator replay = at::detail::createCPUGenerator(123);
  for (int trial = 0; trial < 5; ++trial) {
    const torch::Tensor q = critic->min_of_random_subset(s, a, 2, generator);
    const torch::Tensor members = random_subset(10, 2, torch::kCPU, replay);
    ASSERT_EQ(q.sizes(), (std::vector<int64_t>{9}));
    EXPECT_NE(members[0].item<int64_t>(), members[1].item<int64_t>());
    const torch::Tensor expected = std::get<0>(all.index_select(0, members).min(0));
    EXPECT_TRUE(torch::allclose(q, expected, 1e-5, 1e-5));
  }
  // k = E is the min over everybody.
  EXPECT_TRUE(torch::allclose(critic->min_of_random_subset(s, a, 10), std::get<0>(all.min(0)),
                              1e-5, 1e-5));
  EXPECT_THROW(critic->min_of_random_subset(s, a, 11), std::invalid_argument);
}

TEST(CriticEnsemble, TargetIsADeepCopyThatDoesNotMoveWhenOnlineTrains) {
  torch::manual_seed(3);
  CriticEnsemble online(small_critic());
  CriticEnsemble target = online->clone_target();
  std::vector<torch::Tensor> before;
  for (const auto& p : target->parameters()) before.push_back(p.detach().clone());
  for (const auto& p : target->parameters()) EXPECT_FALSE(p.requires_grad());

  torch::optim::Adam optimizer(online->parameters(), torch::optim::AdamOptions(1e-2));
  const torch::Tensor s = torch::randn({16, 5}), a = torch::randn({16, 3});
  for (int step = 0; step < 5; ++step) {
    optimizer.zero_grad();
    const torch::Tensor loss = (online->forward(s, a) - 1.0).square().mean();
    loss.backward();
    optimizer.step();
  }
  const auto online_params = online->parameters();
  const auto target_params = target->parameters();
  ASSERT_EQ(online_params.size(), target_params.size());
  bool online_moved = false;
  for (size_t i = 0; i < target_params.size(); ++i) {
    EXPECT_TRUE(torch::equal(target_params[i], before[i])) << "target parameter " << i << " moved";
    EXPECT_NE(target_params[i].data_ptr(), online_params[i].data_ptr());
    online_moved = online_moved || !torch::equal(online_params[i], before[i]);
  }
  EXPECT_TRUE(online_moved);
}

TEST(CriticEnsemble, PolyakUpdateOnKnownNumbers) {
  CriticEnsemble online(small_critic(2));
  CriticEnsemble target = online->clone_target();
  {
    torch::NoGradGuard no_grad;
    for (auto& p : online->parameters()) p.fill_(1.0);
    for (auto& p : target->parameters()) p.fill_(0.0);
  }
  polyak_update(target, online, 0.25);
  for (const auto& p : target->parameters())
    EXPECT_TRUE(torch::allclose(p, torch::full_like(p, 0.25)));
  polyak_update(target, online, 0.25);   // 0.75 * 0.25 + 0.25 * 1
  for (const auto& p : target->parameters())
    EXPECT_TRUE(torch::allclose(p, torch::full_like(p, 0.4375)));
  // The online network is untouched.
  for (const auto& p : online->parameters()) EXPECT_TRUE(torch::equal(p, torch::ones_like(p)));
  EXPECT_THROW(polyak_update(target, online, 1.5), std::invalid_argument);
  CriticEnsemble other(small_critic(3));
  EXPECT_THROW(polyak_update(target, other, 0.1), std::invalid_argument);
}

TEST(CriticEnsemble, FrozenParametersLetOnlyTheInputsLearn) {
  CriticEnsemble critic(small_critic(2));
  CriticEnsemble target = critic->clone_target();  // frozen already: must stay so
  const torch::Tensor a = torch::zeros({3, 3}).requires_grad_(true);
  {
    const FrozenParameters frozen(*critic);
    const FrozenParameters frozen_target(*target);
    critic->mean(torch::randn({3, 5}), a).sum().backward();
    for (const auto& p : critic->parameters()) {
      EXPECT_FALSE(p.requires_grad());
      EXPECT_FALSE(p.grad().defined());
    }
  }
  ASSERT_TRUE(a.grad().defined());
  EXPECT_GT(a.grad().abs().sum().item<double>(), 0.0);
  for (const auto& p : critic->parameters()) EXPECT_TRUE(p.requires_grad());
  for (const auto& p : target->parameters()) EXPECT_FALSE(p.requires_grad());
}

TEST(CriticEnsemble, RejectsBadShapesWithAClearError) {
  CriticEnsemble critic(small_critic());
  try {
    critic->forward(torch::randn({4, 6}), torch::randn({4, 3}));
    FAIL() << "expected an error";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("state"), std::string::npos) << e.what();
  }
  EXPECT_THROW(critic->forward(torch::randn({4, 5}), torch::randn({3, 3})), std::invalid_argument);
}

}  // namespace
}  // namespace qwm::models
