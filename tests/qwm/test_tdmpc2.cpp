// TD-MPC2 (agent tdmpc2): its networks' defining properties, the TD target at initialisation and at
// terminals, losses that fall on fixed windows, the windows it samples, the planner's warm start,
// checkpoint round trips (its reach-toy training is EveryBaseline/BaselineTraining in test_baselines.cpp).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/tdmpc2_model.h"
#include "qwm/agent.h"
#include "qwm/run_config.h"
#include "qwm/torchscript_export.h"
#include "toy_windows.h"

namespace qwm {
namespace {

RunConfig tiny_config() {
  auto config = load_run_config({std::string(QWM_SOURCE_DIR) + "/configs/reach1d/tdmpc2.yaml"}, {});
  config.train.progress = false;
  return config;
}

constexpr int64_t kState = 3, kAction = 2;

Batch toy_windows(int64_t n, int64_t H) { return test_util::toy_windows(n, H, kState, kAction); }
using test_util::metric;

TEST(TdMpc2Model, LatentsLieOnTheSimplexAndTheHeadsStartAtZero) {
  models::TdMpc2ModelOptions options;
  options.state_dim = kState, options.action_dim = kAction;
  options.latent_dim = 32, options.mlp_dim = 16, options.encoder_dim = 16;
  models::TdMpc2Model model(options);
  const auto z = model->encode(torch::randn({5, kState}) * 3);
  const auto next = model->next(z, torch::rand({5, kAction}) * 2 - 1);
  for (const auto& latent : {z, next}) {
    EXPECT_EQ(latent.sizes(), (torch::IntArrayRef{5, 32}));
    EXPECT_TRUE(torch::allclose(latent.view({5, 4, 8}).sum(-1), torch::ones({5, 4})));
    EXPECT_GE(latent.min().item<float>(), 0.f);
  }
  // TD-MPC2 zeroes the last layer of the reward and of every Q head: uniform logits, which decode
  // to 0 (the bins are symmetric about 0; up to float rounding of their sum).
  const auto a = torch::rand({5, kAction});
  at::Generator generator = at::detail::createCPUGenerator(3);
  EXPECT_LT(model->two_hot().decode(model->reward_logits(z, a)).abs().max().item<float>(), 1e-6f);
  EXPECT_EQ(model->q_logits(z, a).sizes(), (torch::IntArrayRef{5, 5, 101}));
  EXPECT_LT(model->q_of_random_pair(z, a, /*target=*/true, /*take_min=*/true, generator).abs().max().item<float>(), 1e-6f);
  const auto drawn = model->prior(z, generator);
  EXPECT_LT(drawn.actions.abs().max().item<float>(), 1.f);
  EXPECT_EQ(drawn.scaled_entropy.sizes(), (torch::IntArrayRef{5}));
  options.simnorm_group = 5;  // does not divide 32
  EXPECT_THROW(models::TdMpc2Model{options}, std::invalid_argument);
}

// With the Q heads at 0, y = r whatever the terminal; after training, a terminal row still gets
// exactly r while the others bootstrap.
TEST(TdMpc2, TdTargetIsTheRewardAtInitAndStopsAtTerminals) {
  auto agent = make_agent(tiny_config(), kState, kAction);
  Batch rows{torch::randn({3, kState}), torch::rand({3, kAction}) * 2 - 1, torch::tensor({0.f, 1.f, 0.5f}),
             torch::randn({3, kState}), torch::tensor({0.f, 1.f, 0.f})};
  EXPECT_TRUE(torch::allclose(agent->td_target(rows), rows.rewards, 0, 1e-6));
  const auto windows = toy_windows(32, 3);
  for (int i = 0; i < 30; ++i) agent->update(windows, 1);
  const auto target = agent->td_target(rows);
  EXPECT_FLOAT_EQ(target[1].item<float>(), 1.f);
  EXPECT_NE(target[0].item<float>(), 0.f);
  EXPECT_NE(target[2].item<float>(), 0.5f);
}

TEST(TdMpc2, LossesFallOnFixedWindows) {
  auto agent = make_agent(tiny_config(), kState, kAction);
  const auto windows = toy_windows(64, 3);
  const auto first = agent->update(windows, 1);
  Metrics last;
  for (int i = 0; i < 150; ++i) last = agent->update(windows, 1);
  for (const auto* name : {"reward_loss", "value_loss"})
    EXPECT_LT(metric(last, name), 0.5 * metric(first, name)) << name << " first " << metric(first, name);
  EXPECT_LT(metric(last, "consistency_loss"), metric(first, "consistency_loss"));
  // utd batches of windows: rows that do not split into them are refused.
  EXPECT_THROW(agent->update(toy_windows(5, 2), 1), std::invalid_argument);
}

// sample_updates draws utd batches of windows of consecutive steps of one episode.
TEST(TdMpc2, SamplesUtdBatchesOfWindowsOfConsecutiveSteps) {
  auto agent = make_agent(tiny_config(), 1, 1);
  ReplayBuffer replay(100, 1, 1, 0.0);
  for (int episode = 0; episode < 4; ++episode)
    for (int t = 0; t < 6; ++t)
      replay.add(torch::full({1}, 10.f * episode + t), torch::zeros({1}), 0, torch::full({1}, 10.f * episode + t + 1),
                 false, {0, t == 5});
  const auto batch = agent->sample_updates(replay, 4, 2);
  ASSERT_EQ(batch.size(), 2 * 3 * 4);
  const auto obs = batch.obs.view({2, 3, 4});
  const auto next = batch.next_obs.view({2, 3, 4});
  EXPECT_TRUE(torch::equal(obs.slice(1, 1, 3), next.slice(1, 0, 2)));  // step t + 1 starts where step t ended
  EXPECT_TRUE(torch::equal(obs.floor_divide(10).select(1, 0), obs.floor_divide(10).select(1, 2)));  // one episode
}

// tdmpc2.padded_windows: windows start at any stored step, the padding past an episode's end is
// marked, and no loss sees what the padded rows hold.
TEST(TdMpc2, PaddedWindowsStartAtEveryStepAndTheirPaddingIsLeftOutOfEveryLoss) {
  auto config = tiny_config();
  config.tdmpc2.padded_windows = true;
  ReplayBuffer replay(100, 1, 1, 0.0);
  for (int t = 0; t < 4; ++t)
    replay.add(torch::full({1}, float(t)), torch::zeros({1}), 0, torch::full({1}, t + 1.f), t == 3, {0, t == 3});
  const auto sampled = make_agent(config, 1, 1)->sample_updates(replay, 64, 1);
  ASSERT_TRUE(sampled.valid.defined());
  const auto starts = sampled.obs.view({3, 64}).select(0, 0);
  EXPECT_TRUE(starts.eq(3).any().item<bool>());  // a window may start at the episode's last step
  // A window from step 3 holds one real step; from step 2, two; the rest is padding.
  const auto real = sampled.valid.view({3, 64}).sum(0);
  EXPECT_TRUE(torch::equal(real, (4 - starts).clamp_max(3).to(real.dtype())));

  auto windows = toy_windows(16, 3);
  windows.valid = torch::ones({3 * 16}, torch::kBool);
  windows.valid.slice(0, 2 * 16, 2 * 16 + 8).fill_(false);  // the last step of 8 windows, and
  windows.valid.slice(0, 16 + 4, 16 + 8).fill_(false);      // the last two steps of 4 of them
  windows.valid.slice(0, 2 * 16 + 4, 2 * 16 + 8).fill_(false);
  auto garbled = windows;
  const auto padding = windows.valid.logical_not();
  garbled.rewards = torch::where(padding, torch::full_like(windows.rewards, 3.f), windows.rewards);
  garbled.actions = torch::where(padding.unsqueeze(1), -windows.actions, windows.actions);
  garbled.next_obs = torch::where(padding.unsqueeze(1), windows.next_obs + 2, windows.next_obs);
  auto a = make_agent(config, kState, kAction), b = make_agent(config, kState, kAction);
  for (int i = 0; i < 3; ++i) {
    const auto on_real = a->update(windows, 1), on_garbled = b->update(garbled, 1);
    for (const auto* name : {"consistency_loss", "reward_loss", "value_loss", "grad_norm", "prior_loss"})
      EXPECT_NEAR(metric(on_real, name), metric(on_garbled, name), 1e-5) << name << " update " << i;
  }
  // The same windows without their marks do see the padding.
  windows.valid = torch::Tensor();
  garbled.valid = torch::Tensor();
  EXPECT_NE(metric(a->update(windows, 1), "reward_loss"), metric(b->update(garbled, 1), "reward_loss"));
}

// Within an episode each decision starts from the previous plan shifted by one step; a reset
// forgets it.
TEST(TdMpc2, PlansCarryOverWithinAnEpisode) {
  auto agent = make_agent(tiny_config(), kState, kAction);
  agent->update(toy_windows(32, 3), 1);
  const auto obs = torch::randn({1, kState});
  auto second_decision = [&](bool reset_between) {
    agent->reset_plans();
    agent->generator().set_state(at::detail::createCPUGenerator(11).get_state());
    agent->act_in_episodes(obs, ActMode::Eval, {4});
    if (reset_between) agent->reset_plans();
    return agent->act_in_episodes(obs, ActMode::Eval, {4});
  };
  const auto warm = second_decision(false);
  EXPECT_TRUE(torch::equal(warm, second_decision(false)));
  EXPECT_FALSE(torch::equal(warm, second_decision(true)));
  const auto actions = agent->act(torch::randn({6, kState}), ActMode::Sample);
  EXPECT_EQ(actions.sizes(), (torch::IntArrayRef{6, kAction}));
  EXPECT_LE(actions.abs().max().item<float>(), 1.f);
}

TEST(TdMpc2, CheckpointRoundTripCopiesAndMismatches) {
  auto config = tiny_config();
  auto agent = make_agent(config, kState, kAction);
  for (int i = 0; i < 3; ++i) agent->update(toy_windows(16, 3), 1);
  torch::serialize::OutputArchive out;
  agent->save(out);
  const std::string path = ::testing::TempDir() + "qwm_agent_tdmpc2.pt";
  out.save_to(path);
  auto load_into = [&](Agent& other) {
    torch::serialize::InputArchive in;
    in.load_from(path);
    other.load(in);
  };
  auto restored = make_agent(config, kState, kAction);
  load_into(*restored);
  const auto obs = torch::randn({4, kState});
  EXPECT_TRUE(torch::equal(agent->act(obs, ActMode::Eval), restored->act(obs, ActMode::Eval)));
  EXPECT_TRUE(torch::equal(agent->act(obs, ActMode::Sample), restored->act(obs, ActMode::Sample)));
  // The running Q scale travels too: the next update's metrics agree.
  EXPECT_EQ(agent->update(toy_windows(16, 3), 1), restored->update(toy_windows(16, 3), 1));

  auto other_seed = config;
  other_seed.seed = 9;
  auto copy = make_agent(other_seed, kState, kAction);
  copy_networks(*agent, *copy);
  copy->generator().set_state(agent->generator().get_state());
  EXPECT_TRUE(torch::equal(agent->act(obs, ActMode::Eval), copy->act(obs, ActMode::Eval)));

  auto wider = config;
  wider.tdmpc2.model.mlp_dim = 48;
  auto mismatched = make_agent(wider, kState, kAction);
  try {
    load_into(*mismatched);
    ADD_FAILURE() << "loading into other network sizes must fail";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("other network sizes"), std::string::npos) << e.what();
  }
  auto rlpd = config;
  rlpd.agent = "rlpd";
  auto other_kind = make_agent(rlpd, kState, kAction);
  EXPECT_THROW(load_into(*other_kind), std::runtime_error);
  EXPECT_THROW(agent->export_policy(::testing::TempDir() + "tdmpc2.ts", {}), std::runtime_error);
}

}  // namespace
}  // namespace qwm
