// Every agent (rlpd, expo and the baselines idql, fql, awr, dsrl, qsm, qam): TD targets on a hand-built batch
// (terminal vs truncated), losses that fall on a fixed batch, checkpoint round trips and mismatch
// errors.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "qwm/agent.h"
#include "qwm/agent_base.h"
#include "qwm/run_config.h"

namespace qwm {
namespace {

RunConfig small_config(const std::string& agent) {
  RunConfig config;
  config.agent = agent;
  config.seed = 5;
  config.critic.ensemble_size = 4;
  config.critic.hidden_sizes = {32, 32};
  config.actor.hidden_sizes = {32, 32};
  config.flow.width = 32;
  config.flow.blocks = 1;
  config.flow.time_embedding_dim = 8;
  config.flow.sampling_steps = 3;
  config.edit.hidden_sizes = {32, 32};
  config.expo.otf_samples = 4;
  config.value.hidden_sizes = {32, 32};
  config.fql.policy.hidden_sizes = {32, 32};
  config.idql.samples = 4;
  config.train.backup_entropy = false;
  config.train.lr = 1e-3;
  return config;
}

// Makes every member of `ensemble` output the constant c (output layer weight 0, bias c).
void make_constant(models::CriticEnsemble& ensemble, float c) {
  ASSERT_TRUE(ensemble);
  torch::NoGradGuard no_grad;
  const auto params = ensemble->parameters();
  // The output layer is the last weight [E, in, 1] and bias [E, 1, 1] registered.
  std::vector<torch::Tensor> output;
  for (const auto& p : params)
    if (p.dim() == 3 && p.size(-1) == 1) output.push_back(p);
  ASSERT_GE(output.size(), 2u);
  for (auto& p : output) (p.size(1) == 1 ? p.fill_(c) : p.zero_());
}

void make_target_constant(Agent& agent, float c) {
  make_constant(dynamic_cast<detail::AgentBase&>(agent).target_critic_network(), c);
}

Batch hand_batch() {
  // Rows: running transition (r 0), success terminal (r 1), horizon truncation (r 0.5, bootstraps),
  // all with the same next state.
  return {torch::randn({3, 3}), torch::rand({3, 2}) * 2 - 1, torch::tensor({0.f, 1.f, 0.5f}),
          torch::randn({1, 3}).expand({3, 3}).contiguous(), torch::tensor({0.f, 1.f, 0.f})};
}

// idql and awr bootstrap from V(s'), the others from the target critics at a policy action.
bool bootstraps_from_q(const std::string& kind) { return kind != "idql" && kind != "awr"; }

Batch fixed_batch(int64_t n) {
  torch::manual_seed(0);
  auto obs = torch::randn({n, 3});
  auto actions = torch::tanh(obs.narrow(1, 0, 2));
  return {obs, actions, (obs.select(1, 2) > 0).to(torch::kFloat32), torch::randn({n, 3}), torch::zeros({n})};
}

class Agents : public ::testing::TestWithParam<std::string> {};

TEST_P(Agents, TdTargetStopsAtTerminalsAndBootstrapsThroughTruncation) {
  auto agent = make_agent(small_config(GetParam()), 3, 2);
  if (bootstraps_from_q(GetParam())) make_target_constant(*agent, 2.f);
  const auto target = agent->td_target(hand_batch());
  const double gamma = 0.99;
  if (bootstraps_from_q(GetParam())) {
    EXPECT_NEAR(target[0].item<double>(), gamma * 2.0, 1e-5);
  }
  EXPECT_NEAR(target[1].item<double>(), 1.0, 1e-5);
  EXPECT_NEAR((target[2] - target[0]).item<double>(), 0.5, 1e-5);
}

TEST_P(Agents, CriticLossFallsOnAFixedBatch) {
  auto agent = make_agent(small_config(GetParam()), 3, 2);
  const auto batch = fixed_batch(64);
  const double first = agent->update_critic(batch)[0].second;
  double last = first;
  for (int i = 0; i < 60; ++i) last = agent->update_critic(batch)[0].second;
  EXPECT_LT(last, 0.5 * first) << "first " << first << " last " << last;
}

TEST_P(Agents, PolicyLossFallsOnAFixedBatch) {
  // A negligible temperature: the actor loss is then -Q alone (the temperature step would
  // otherwise move the loss on its own).
  auto config = small_config(GetParam());
  config.train.init_temperature = 1e-6;
  auto agent = make_agent(config, 3, 2);
  const auto batch = fixed_batch(128);
  for (int i = 0; i < 30; ++i) agent->update_critic(batch);
  // RLPD: actor_loss; the others: flow_loss (then EXPO's edit_loss, FQL's distillation). Average 10
  // steps at the start and the end.
  const auto name = GetParam() == "rlpd" ? "actor_loss" : "flow_loss";
  auto loss_of = [&](const Metrics& m) {
    for (const auto& [key, value] : m)
      if (key == name) return value;
    ADD_FAILURE() << "no metric " << name;
    return 0.0;
  };
  double early = 0, late = 0;
  for (int i = 0; i < 10; ++i) early += loss_of(agent->update_policy(batch));
  for (int i = 0; i < 80; ++i) agent->update_policy(batch);
  for (int i = 0; i < 10; ++i) late += loss_of(agent->update_policy(batch));
  EXPECT_LT(late, early) << name << " early " << early / 10 << " late " << late / 10;
}

TEST_P(Agents, UpdateRunsUtdCriticStepsAndActsInBounds) {
  auto agent = make_agent(small_config(GetParam()), 3, 2);
  const auto metrics = agent->update(fixed_batch(4 * 16), 4);
  EXPECT_EQ(metrics[0].first, "critic_loss");
  EXPECT_TRUE(std::isfinite(metrics[0].second));
  for (auto mode : {ActMode::Sample, ActMode::Eval}) {
    const auto actions = agent->act(torch::randn({5, 3}), mode);
    EXPECT_EQ(actions.sizes(), (torch::IntArrayRef{5, 2}));
    EXPECT_LE(actions.abs().max().item<float>(), 1.f);
  }
  EXPECT_THROW(agent->update(fixed_batch(10), 3), std::invalid_argument);
}

TEST_P(Agents, CheckpointRoundTripAndMismatch) {
  auto config = small_config(GetParam());
  auto agent = make_agent(config, 3, 2);
  agent->update(fixed_batch(32), 2);
  torch::serialize::OutputArchive out;
  agent->save(out);
  const std::string path = ::testing::TempDir() + "qwm_agent_" + GetParam() + ".pt";
  out.save_to(path);

  auto restored = make_agent(config, 3, 2);
  torch::serialize::InputArchive in;
  in.load_from(path);
  restored->load(in);
  const auto obs = torch::randn({4, 3});
  EXPECT_TRUE(torch::allclose(agent->act(obs, ActMode::Eval), restored->act(obs, ActMode::Eval)));
  // Same generator state: the next stochastic action is the same too.
  EXPECT_TRUE(torch::allclose(agent->act(obs, ActMode::Sample), restored->act(obs, ActMode::Sample)));

  auto wider = config;
  wider.critic.hidden_sizes = {48, 32};
  wider.value.hidden_sizes = {48, 32};  // awr has no critic
  auto mismatched = make_agent(wider, 3, 2);
  torch::serialize::InputArchive again;
  again.load_from(path);
  try {
    mismatched->load(again);
    ADD_FAILURE() << "loading into other network sizes must fail";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("other network sizes"), std::string::npos) << e.what();
  }
  auto other_kind = config;
  other_kind.agent = GetParam() == "rlpd" ? "expo" : "rlpd";
  auto other = make_agent(other_kind, 3, 2);
  torch::serialize::InputArchive third;
  third.load_from(path);
  EXPECT_THROW(other->load(third), std::runtime_error);
}

// train.overlap's acting copy: after copy_networks a second agent acts and scores as the first.
TEST_P(Agents, CopiedNetworksActAndScoreAsTheSource) {
  auto config = small_config(GetParam());
  auto learner = make_agent(config, 3, 2);
  learner->update(fixed_batch(32), 2);
  auto other_seed = config;
  other_seed.seed = 6;
  auto copy = make_agent(other_seed, 3, 2);
  const auto obs = torch::randn({4, 3});
  const auto actions = torch::rand({4, 2}) * 2 - 1;
  // The flow agents' evaluation policies sample too: both draw from generators in one state.
  auto act_alike = [&] {
    copy->generator().set_state(learner->generator().get_state());
    return torch::equal(learner->act(obs, ActMode::Eval), copy->act(obs, ActMode::Eval));
  };
  EXPECT_FALSE(act_alike());
  copy_networks(*learner, *copy);
  EXPECT_TRUE(act_alike());
  EXPECT_TRUE(torch::equal(learner->q_estimate(obs, actions).q, copy->q_estimate(obs, actions).q));
  auto wider = config;
  wider.critic.hidden_sizes = {48, 32};
  wider.value.hidden_sizes = {48, 32};
  auto mismatched = make_agent(wider, 3, 2);
  EXPECT_THROW(copy_networks(*learner, *mismatched), std::invalid_argument);
  auto other_kind = config;
  other_kind.agent = GetParam() == "rlpd" ? "expo" : "rlpd";
  auto other = make_agent(other_kind, 3, 2);
  EXPECT_THROW(copy_networks(*learner, *other), std::invalid_argument);
}

INSTANTIATE_TEST_SUITE_P(EveryAgent, Agents, ::testing::Values("rlpd", "expo", "idql", "fql", "awr", "dsrl", "qsm", "qam"));

TEST(Rlpd, BackupEntropyLowersTheTarget) {
  auto config = small_config("rlpd");
  config.train.backup_entropy = true;
  config.train.init_temperature = 10.0;
  auto agent = make_agent(config, 3, 2);
  make_target_constant(*agent, 2.f);
  const auto batch = hand_batch();
  const auto with_entropy = agent->td_target(batch);
  // The terminal row has no bootstrap, so no entropy term either.
  EXPECT_NEAR(with_entropy[1].item<double>(), 1.0, 1e-5);
  // Tanh-Gaussian log-densities of a fresh actor are positive or negative; the term changes the target.
  EXPECT_GT(std::abs(with_entropy[0].item<double>() - 0.99 * 2.0), 1e-3);
}

// expo.act_critic = target_mean ranks EXPO's OTF candidates by the target critics alone: with the
// target constant every candidate ties and the first (the first base sample) is taken, whatever the
// online critics say, exactly as the online mean does when the online critics are the constant ones.
TEST(ExpoActCritic, TheTargetRuleReadsOnlyTheTargetCritics) {
  auto config = small_config("expo");
  auto online_constant = make_agent(config, 3, 2);
  auto online_random = make_agent(config, 3, 2);
  config.expo.act_critic = search::parse_critic_reduction("target_mean");
  auto target_constant = make_agent(config, 3, 2);
  make_constant(dynamic_cast<detail::AgentBase&>(*online_constant).critic_network(), 1.f);
  make_target_constant(*target_constant, 1.f);
  const auto obs = torch::randn({16, 3});
  const auto first = online_constant->act(obs, ActMode::Eval);
  EXPECT_TRUE(torch::equal(target_constant->act(obs, ActMode::Eval), first));
  EXPECT_FALSE(torch::equal(online_random->act(obs, ActMode::Eval), first)) << "the online critics rank otherwise";
  EXPECT_EQ(search::to_string(load_run_config({}, {"expo.act_critic=target_min2"}).expo.act_critic), "target_min2");
  EXPECT_THROW(load_run_config({}, {"expo.act_critic=median"}), config::ConfigError);
}

}  // namespace
}  // namespace qwm
