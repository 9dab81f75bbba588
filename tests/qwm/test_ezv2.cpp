// EfficientZero V2 (agent ezv2): its networks' starting heads and policy density, the TD target at
// terminals, losses that fall on fixed windows, both policy targets, acting by the search and by the
// policy head, checkpoint round trips and config errors (its reach-toy training is
// EveryBaseline/BaselineTraining in test_baselines.cpp; the improved policy is in test_gumbel_search.cpp).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "error_of.h"
#include "models/ezv2_model.h"
#include "qwm/agent.h"
#include "qwm/run_config.h"
#include "qwm/torchscript_export.h"
#include "toy_windows.h"

namespace qwm {
namespace {

RunConfig tiny_config() {
  auto config = load_run_config({std::string(QWM_SOURCE_DIR) + "/configs/reach1d/ezv2.yaml"}, {});
  config.train.progress = false;
  return config;
}

constexpr int64_t kState = 3;

Batch toy_windows(int64_t n, int64_t H, int64_t action_dim) { return test_util::toy_windows(n, H, kState, action_dim); }
using test_util::metric;

// The reward and policy heads' last layers start at zero: r = 0, and the policy is the tanh of
// N(0, (softplus(1) + min_std)^2), whose log density at a is log N(atanh a) - log(1 - a^2).
TEST(EzV2Model, RewardStartsAtZeroAndThePolicyDensityIsTheSquashedGaussians) {
  models::EzV2ModelOptions options;
  options.state_dim = kState, options.action_dim = 1;
  options.latent_dim = 8, options.block_dim = 16, options.head_dim = 16, options.projection_dim = 16;
  models::EzV2Model model(options);
  const auto z = model->represent(torch::randn({4, kState}));
  const auto next = model->next(z, torch::rand({4, 1}) * 2 - 1);
  EXPECT_EQ(next.sizes(), (torch::IntArrayRef{4, 8}));
  EXPECT_LT(model->reward(next).abs().max().item<float>(), 1e-6f);
  const auto policy = model->policy(z);
  const double std = std::log1p(std::exp(1.0)) + 0.1;
  EXPECT_TRUE(torch::allclose(policy.mean, torch::zeros({4, 1})));
  EXPECT_TRUE(torch::allclose(policy.std, torch::full({4, 1}, std)));
  const double a = 0.5, u = std::atanh(a);
  const double by_hand = -0.5 * (u / std) * (u / std) - std::log(std) - 0.5 * std::log(2 * M_PI) - std::log(1 - a * a);
  const auto density = policy.log_prob(torch::full({4, 1, 1}, a));
  EXPECT_EQ(density.sizes(), (torch::IntArrayRef{4, 1}));
  EXPECT_NEAR(density[0][0].item<double>(), by_hand, 1e-5);
  // Actions at the bounds are clipped to +-0.999 first: finite densities.
  EXPECT_TRUE(torch::isfinite(policy.log_prob(torch::ones({4, 1, 1}))).all().item<bool>());
  options.min_std = 0;
  EXPECT_THROW(models::EzV2Model{options}, std::invalid_argument);
}

// y = r + gamma (1 - terminal) V'(s'): a terminal row gets exactly r.
TEST(EzV2, TdTargetStopsAtTerminals) {
  auto agent = make_agent(tiny_config(), kState, 1);
  Batch rows{torch::randn({3, kState}), torch::rand({3, 1}) * 2 - 1, torch::tensor({0.f, 1.f, 0.5f}),
             torch::randn({3, kState}), torch::tensor({0.f, 1.f, 0.f})};
  const auto target = agent->td_target(rows);
  EXPECT_FLOAT_EQ(target[1].item<float>(), 1.f);
  EXPECT_NE(target[0].item<float>(), 0.f);
}

// One action dimension learns towards the improved policy over the arms, several towards the
// search's chosen action: both fit their fixed windows.
TEST(EzV2, LossesFallOnFixedWindowsForOneAndForSeveralActionDimensions) {
  for (const int64_t action_dim : {1, 2}) {
    auto agent = make_agent(tiny_config(), kState, action_dim);
    const auto windows = toy_windows(32, 5, action_dim);
    const auto first = agent->update(windows, 1);
    Metrics last;
    for (int i = 0; i < 150; ++i) last = agent->update(windows, 1);
    for (const auto* name : {"reward_loss", "value_loss"})
      EXPECT_LT(metric(last, name), 0.5 * metric(first, name)) << name << " first " << metric(first, name) << ", A " << action_dim;
    EXPECT_LT(metric(last, "consistency_loss"), metric(first, "consistency_loss")) << action_dim;
    EXPECT_LT(metric(last, "consistency_loss"), -0.9) << "predicted and encoded latents align, A " << action_dim;
    EXPECT_TRUE(std::isfinite(metric(last, "policy_loss"))) << action_dim;
    // The learning rate warms up linearly over ezv2.warmup = 100 updates.
    EXPECT_NEAR(metric(first, "lr"), 0.001 / 100, 1e-12);
    EXPECT_NEAR(metric(last, "lr"), 0.001, 1e-12);
  }
  auto agent = make_agent(tiny_config(), kState, 1);
  EXPECT_THROW(agent->update(toy_windows(3, 2, 1), 1), std::invalid_argument);  // 6 rows are not windows of 5 steps
}

// The search picks among its arms; with plan = false the policy head acts (its tanh mean in Eval).
TEST(EzV2, ActsBySearchOrByThePolicyHead) {
  auto config = tiny_config();
  auto agent = make_agent(config, kState, 2);
  agent->update(toy_windows(16, 5, 2), 1);
  const auto obs = torch::randn({6, kState});
  for (const auto mode : {ActMode::Sample, ActMode::Eval}) {
    const auto actions = agent->act(obs, mode);
    EXPECT_EQ(actions.sizes(), (torch::IntArrayRef{6, 2}));
    EXPECT_LE(actions.abs().max().item<float>(), 1.f);
  }
  config.ezv2.plan = false;
  auto head = make_agent(config, kState, 2);
  EXPECT_TRUE(torch::equal(head->act(obs, ActMode::Eval), head->act(obs, ActMode::Eval)));
  EXPECT_FALSE(torch::equal(head->act(obs, ActMode::Sample), head->act(obs, ActMode::Sample)));
  // The search's critic over observations is r(z') + gamma V(z'), with no spread.
  const auto estimate = agent->q_estimate(obs, torch::zeros({6, 2}));
  EXPECT_EQ(estimate.q.sizes(), (torch::IntArrayRef{6}));
  EXPECT_TRUE(torch::equal(estimate.spread, torch::zeros({6})));
}

TEST(EzV2, CheckpointRoundTripCopiesAndMismatches) {
  auto config = tiny_config();
  config.ezv2.target_every = 2;
  auto agent = make_agent(config, kState, 1);
  for (int i = 0; i < 3; ++i) agent->update(toy_windows(16, 5, 1), 1);
  torch::serialize::OutputArchive out;
  agent->save(out);
  const std::string path = ::testing::TempDir() + "qwm_agent_ezv2.pt";
  out.save_to(path);
  auto load_into = [&](Agent& other) {
    torch::serialize::InputArchive in;
    in.load_from(path);
    other.load(in);
  };
  auto restored = make_agent(config, kState, 1);
  load_into(*restored);
  const auto obs = torch::randn({4, kState});
  EXPECT_TRUE(torch::equal(agent->act(obs, ActMode::Eval), restored->act(obs, ActMode::Eval)));
  EXPECT_TRUE(torch::equal(agent->act(obs, ActMode::Sample), restored->act(obs, ActMode::Sample)));
  // The target model and the update count (warm-up, target refresh) travel too: the next updates agree.
  for (int i = 0; i < 2; ++i)
    EXPECT_EQ(agent->update(toy_windows(16, 5, 1), 1), restored->update(toy_windows(16, 5, 1), 1)) << i;

  auto other_seed = config;
  other_seed.seed = 9;
  auto copy = make_agent(other_seed, kState, 1);
  copy_networks(*agent, *copy);
  copy->generator().set_state(agent->generator().get_state());
  EXPECT_TRUE(torch::equal(agent->act(obs, ActMode::Eval), copy->act(obs, ActMode::Eval)));

  auto wider = config;
  wider.ezv2.model.head_dim = 48;
  auto mismatched = make_agent(wider, kState, 1);
  try {
    load_into(*mismatched);
    ADD_FAILURE() << "loading into other network sizes must fail";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("other network sizes"), std::string::npos) << e.what();
  }
  auto rlpd = config;
  rlpd.agent = "rlpd";
  auto other_kind = make_agent(rlpd, kState, 1);
  EXPECT_THROW(load_into(*other_kind), std::runtime_error);
  EXPECT_THROW(agent->export_policy(::testing::TempDir() + "ezv2.ts", {}), std::runtime_error);
}

TEST(EzV2, ConfigErrorsNameTheKey) {
  for (const std::string override :
       {"ezv2.unroll=0", "ezv2.value_coef=-1", "ezv2.target_every=0", "ezv2.model.min_std=0", "ezv2.gumbel.simulations=0",
        "ezv2.gumbel.noise=maybe", "ezv2.gumbel.discount=0.9"}) {
    const auto message = test_util::error_of<config::ConfigError>([&] { load_run_config({}, {"agent=ezv2", override}); });
    const auto key = override.substr(0, override.find('='));
    EXPECT_NE(message.find(key), std::string::npos) << override << ": " << message;
  }
  // Checked across fields once the config is read: the section named is ezv2's, not search's.
  const auto message = test_util::error_of<config::ConfigError>(
      [] { load_run_config({}, {"agent=ezv2", "ezv2.gumbel.root_samples=4", "ezv2.gumbel.policy_samples=6"}); });
  EXPECT_NE(message.find("ezv2.gumbel.policy_samples"), std::string::npos) << message;
}

}  // namespace
}  // namespace qwm
