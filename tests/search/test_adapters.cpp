// The adapters from models/ to the search interfaces, on small random networks.
#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include "models/random.h"
#include "search/adapters.h"
#include "search/tree_search.h"

namespace qwm::search {
namespace {

constexpr int64_t S = 5, A = 3;

struct Nets {
  models::CriticEnsemble critic{nullptr};
  models::GaussianActor actor{nullptr};
  models::FlowPolicy flow{nullptr};
  models::EditPolicy edit{nullptr};
  models::DynamicsModel dynamics{nullptr};
  Nets(bool stochastic_dynamics = false) {
    torch::manual_seed(0);
    models::CriticEnsembleOptions c;
    c.state_dim = S, c.action_dim = A, c.ensemble_size = 3, c.hidden_sizes = {16, 16};
    critic = models::CriticEnsemble(c);
    models::GaussianActorOptions g;
    g.state_dim = S, g.action_dim = A, g.hidden_sizes = {16};
    actor = models::GaussianActor(g);
    models::FlowPolicyOptions f;
    f.state_dim = S, f.action_dim = A, f.time_embedding_dim = 8, f.blocks = 1, f.width = 16;
    f.sampling_steps = 3;
    flow = models::FlowPolicy(f);
    models::EditPolicyOptions e;
    e.state_dim = S, e.action_dim = A, e.hidden_sizes = {16}, e.beta = 0.1;
    edit = models::EditPolicy(e);
    models::DynamicsModelOptions d;
    d.state_dim = S, d.action_dim = A, d.hidden_sizes = {16, 16};
    d.gaussian = stochastic_dynamics;
    dynamics = models::DynamicsModel(d);
  }
};

at::Generator generator(uint64_t seed) { return at::detail::createCPUGenerator(seed); }

TEST(SearchAdapters, GaussianActorSamplerDrawsTheActor) {
  Nets nets;
  GaussianActorSampler sampler(nets.actor);
  const auto s = torch::randn({4, S});
  auto g1 = generator(1), g2 = generator(1);
  const auto a = sampler.sample(State(s), 6, g1);
  EXPECT_EQ(a.sizes(), (std::vector<int64_t>{4, 6, A}));
  EXPECT_TRUE(torch::equal(a, nets.actor->sample(s, 6, g2).actions));
  EXPECT_THROW(sampler.sample(State(std::vector<torch::Tensor>{s, s}), 2, g1), std::invalid_argument);
}

TEST(SearchAdapters, ExpoProposals) {
  Nets nets;
  const auto s = torch::randn({2, S});
  {
    ExpoSampler edited(nets.flow, nets.edit, ExpoProposal::Edited);
    auto g1 = generator(3), g2 = generator(3);
    const auto a = edited.sample(State(s), 5, g1);
    const auto base = nets.flow->sample(s, 5, g2);
    EXPECT_TRUE(torch::allclose(a, nets.edit->edit(s, base, g2).edited));
    EXPECT_LE((a - base).abs().max().item<double>(), 0.1 + 1e-6);  // within beta of the base
  }
  {
    ExpoSampler both(nets.flow, nets.edit, ExpoProposal::BaseAndEdited);
    auto g1 = generator(4), g2 = generator(4);
    const auto a = both.sample(State(s), 5, g1);  // 3 base, then the edits of the first 2
    ASSERT_EQ(a.size(1), 5);
    const auto base = nets.flow->sample(s, 3, g2);
    EXPECT_TRUE(torch::allclose(a.narrow(1, 0, 3), base));
    EXPECT_TRUE(
        torch::allclose(a.narrow(1, 3, 2), nets.edit->edit(s, base.narrow(1, 0, 2), g2).edited));
  }
  {
    EnsembleCritic critic(nets.critic);
    ExpoSampler otf(nets.flow, nets.edit, ExpoProposal::Otf, &critic, 4);
    auto g1 = generator(5), g2 = generator(5);
    const auto a = otf.sample(State(s), 3, g1);
    ASSERT_EQ(a.sizes(), (std::vector<int64_t>{2, 3, A}));
    // Candidate i is the best by mean Q of its own 4 base draws and their 4 edits.
    const auto base = nets.flow->sample(s, 12, g2).view({2, 3, 4, A});
    const auto edits = nets.edit->edit(s, base.flatten(1, 2), g2).edited.view_as(base);
    const auto draws = torch::cat({base, edits}, 2);
    for (int64_t b = 0; b < 2; ++b) {
      for (int64_t i = 0; i < 3; ++i) {
        const auto q = nets.critic->mean(s[b].expand({8, S}), draws[b][i]);
        EXPECT_TRUE(torch::allclose(a[b][i], draws[b][i][q.argmax().item<int64_t>()]));
      }
    }
    EXPECT_THROW(ExpoSampler(nets.flow, nets.edit, ExpoProposal::Otf), std::invalid_argument);
  }
  EXPECT_EQ(parse_expo_proposal("base_and_edited"), ExpoProposal::BaseAndEdited);
  EXPECT_EQ(to_string(parse_expo_proposal("OTF")), "otf");
  EXPECT_THROW(parse_expo_proposal("best"), std::invalid_argument);
}

// The baselines' samplers: n flow draws (idql, awr) and n draws of FQL's one-step policy, clipped.
TEST(SearchAdapters, FlowAndOneStepSamplers) {
  Nets nets;
  const auto s = torch::randn({4, S});
  auto g1 = generator(2), g2 = generator(2);
  FlowSampler flow(nets.flow);
  EXPECT_TRUE(torch::equal(flow.sample(State(s), 5, g1), nets.flow->sample(s, 5, g2)));
  models::MLPOptions o;
  o.input_dim = S + A, o.output_dim = A, o.hidden_sizes = {16};
  models::MLP policy(o);
  {
    torch::NoGradGuard no_grad;
    policy->linears().back()->bias.fill_(3.0);  // pushes most outputs past the bounds
  }
  OneStepPolicySampler one_step(policy);
  auto g3 = generator(3), g4 = generator(3);
  const auto a = one_step.sample(State(s), 6, g3);
  ASSERT_EQ(a.sizes(), (std::vector<int64_t>{4, 6, A}));
  EXPECT_LE(a.max().item<float>(), 1.f);
  const auto noise = models::standard_normal({4, 6, A}, s.options(), g4);
  EXPECT_TRUE(torch::allclose(a, policy->forward(torch::cat({s.unsqueeze(1).expand({4, 6, S}), noise}, 2)).clamp(-1, 1)));
  models::MLPOptions wrong = o;
  wrong.input_dim = A;
  EXPECT_THROW(OneStepPolicySampler{models::MLP(wrong)}, std::invalid_argument);
}

// DSRL's sampler: the actor's noise draws, scaled, through the flow's integration.
TEST(SearchAdapters, NoiseSpaceSamplerDecodesTheActorsNoise) {
  Nets nets;
  const auto s = torch::randn({3, S});
  NoiseSpaceSampler sampler(nets.actor, nets.flow, 1.5);
  auto g1 = generator(4), g2 = generator(4);
  const auto a = sampler.sample(State(s), 5, g1);
  ASSERT_EQ(a.sizes(), (std::vector<int64_t>{3, 5, A}));
  const auto noise = nets.actor->sample(s, 5, g2).actions * 1.5;
  EXPECT_TRUE(torch::allclose(a, nets.flow->sample_from_noise(s, noise)));
}

// Search with V: every action of a state scores V(s).
TEST(SearchAdapters, ValueCriticScoresTheStateForEveryAction) {
  models::ValueNetOptions o;
  o.state_dim = S, o.hidden_sizes = {16};
  models::ValueNet value(o);
  ValueCritic critic(value);
  const auto s = torch::randn({3, S});
  const auto q1 = critic.q(State(s), torch::ones({3, A})), q2 = critic.q(State(s), -torch::ones({3, A}));
  EXPECT_TRUE(torch::equal(q1, q2));
  EXPECT_TRUE(torch::equal(q1, value->forward(s)));
  EXPECT_FALSE(critic.q_with_spread(State(s), torch::ones({3, A})).spread.defined());
  EXPECT_FALSE(critic.reads_actions());  // so a kernel may pass no actions at all
  EXPECT_TRUE(torch::equal(critic.q(State(s), torch::Tensor()), q1));
  EXPECT_THROW(critic.q(State(s), torch::ones({2, A})), std::invalid_argument);
}

// EZ-V2's latent search reads V(z) without an action and r(z') off the state its dynamics just
// predicted; from observations its critic is r(z') + discount V(z') of the action.
TEST(SearchAdapters, EzV2ValueReadsNoActionAndItsRewardReadsThePredictedState) {
  torch::manual_seed(0);
  models::EzV2ModelOptions o;
  o.state_dim = S, o.action_dim = A, o.latent_dim = 8, o.block_dim = 16, o.action_embed_dim = 8, o.head_dim = 16,
  o.projection_dim = 16;
  models::EzV2Model model(o);
  c10::InferenceMode guard;
  const auto s = torch::randn({4, S}), a = torch::rand({4, A}) * 2 - 1;
  const auto z = model->represent(s);
  EzV2Critic latent(model, /*observations=*/false, 0.9), observed(model, /*observations=*/true, 0.9);
  EXPECT_FALSE(latent.reads_actions());
  EXPECT_TRUE(observed.reads_actions());
  EXPECT_TRUE(torch::equal(latent.q(State(z), torch::Tensor()), model->value(z)));
  const auto next = model->next(z, a);
  EXPECT_TRUE(torch::allclose(observed.q(State(s), a), model->reward(next) + 0.9 * model->value(next)));
  EzV2Dynamics dynamics(model);
  EzV2Reward reward(model);
  auto g = generator(0);
  const auto stepped = dynamics.step(State(z), a, 1, g).flatten_batch(2);
  EXPECT_TRUE(torch::equal(reward.reward_given_next(State(z), a, stepped), reward.reward(State(z), a)));
}

TEST(SearchAdapters, WorldModelAndCritic) {
  Nets nets, stochastic(true);
  DynamicsWorldModel world(nets.dynamics), noisy(stochastic.dynamics);
  EXPECT_TRUE(world.is_deterministic());
  EXPECT_FALSE(noisy.is_deterministic());
  const auto s = torch::randn({4, S}), a = torch::rand({4, A}) * 2 - 1;
  auto g = generator(0);
  const auto next = world.step(State(s), a, 3, g);
  ASSERT_EQ(next[0].sizes(), (std::vector<int64_t>{4, 3, S}));
  EXPECT_TRUE(torch::allclose(next[0].select(1, 2), nets.dynamics->predict(s, a)));
  const auto all = nets.critic->forward(s, a);  // [E, B]
  EXPECT_TRUE(torch::allclose(EnsembleCritic(nets.critic).q(State(s), a), all.mean(0), 1e-5, 1e-6));
  EXPECT_TRUE(torch::equal(EnsembleCritic(nets.critic, CriticReduction{CriticReduction::Kind::Min}).q(State(s), a),
                           all.amin(0)));
  EXPECT_TRUE(torch::equal(EnsembleCritic(nets.critic, parse_critic_reduction("max")).q(State(s), a),
                           all.amax(0)));
  EXPECT_THROW(parse_critic_reduction("median"), std::invalid_argument);
}

TEST(SearchAdapters, PessimisticReductionsAndSpreadByHand) {
  Nets nets;
  const auto s = torch::randn({5, S}), a = torch::rand({5, A}) * 2 - 1;
  const auto all = nets.critic->forward(s, a);  // [E, B]
  const auto mean = all.mean(0), sd = all.std(0);
  // lcb(k) = mean - k * std over the members; its spread is that same std.
  EnsembleCritic lcb(nets.critic, parse_critic_reduction("lcb(2)"));
  EXPECT_TRUE(torch::allclose(lcb.q(State(s), a), mean - 2 * sd, 1e-5, 1e-6));
  const auto estimate = lcb.q_with_spread(State(s), a);
  EXPECT_TRUE(torch::allclose(estimate.q, mean - 2 * sd, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(estimate.spread, sd, 1e-5, 1e-6));
  // min2: the min of two distinct members, never below the min of all nor above the mean of all.
  auto g = generator(3);
  EnsembleCritic pair(nets.critic, parse_critic_reduction("min2"), &g);
  for (int draw = 0; draw < 5; ++draw) {
    const auto q = pair.q_with_spread(State(s), a).q;
    EXPECT_TRUE((q >= all.amin(0) - 1e-6).all().item<bool>());
    EXPECT_TRUE((q <= all.amax(0) + 1e-6).all().item<bool>());
    // It equals the min over some pair of members, in every row at once.
    bool some_pair = false;
    for (int64_t i = 0; i < all.size(0); ++i)
      for (int64_t j = i + 1; j < all.size(0); ++j)
        some_pair = some_pair || torch::allclose(q, torch::min(all[i], all[j]), 1e-6, 1e-7);
    EXPECT_TRUE(some_pair);
  }
  EXPECT_THROW(EnsembleCritic(nets.critic, parse_critic_reduction("min2")), std::invalid_argument);
  for (const char* text : {"mean", "min", "max", "min2", "lcb(1.5)", "lcb(0)"})
    EXPECT_EQ(to_string(parse_critic_reduction(text)), text);
  for (const char* bad : {"lcb()", "lcb(-1)", "lcb(x)", "lcb(nan)", "mean2"})
    EXPECT_THROW(parse_critic_reduction(bad), std::invalid_argument) << bad;
}

TEST(SearchAdapters, TargetReductionsReduceTheTargetEnsemble) {
  Nets nets;
  torch::manual_seed(1);
  models::CriticEnsemble target_net(nets.critic->options());  // stands in for the Polyak copy
  const auto s = torch::randn({5, S}), a = torch::rand({5, A}) * 2 - 1;
  const auto online = nets.critic->forward(s, a), target = target_net->forward(s, a);  // [E, B]
  ASSERT_FALSE(torch::allclose(online.mean(0), target.mean(0)));
  auto g = generator(4);
  EnsembleCritic target_mean(nets.critic, parse_critic_reduction("target_mean"), &g, target_net);
  EnsembleCritic target_min(nets.critic, parse_critic_reduction("TARGET_min"), &g, target_net);
  EnsembleCritic online_mean(nets.critic, parse_critic_reduction("mean"), &g, target_net);
  EXPECT_TRUE(torch::allclose(target_mean.q(State(s), a), target.mean(0), 1e-5, 1e-6));
  EXPECT_TRUE(torch::equal(target_min.q(State(s), a), target.amin(0)));
  EXPECT_TRUE(torch::allclose(online_mean.q(State(s), a), online.mean(0), 1e-5, 1e-6));
  // target_min2: the min of some pair of the target's members, none of the online ones.
  EnsembleCritic pair(nets.critic, parse_critic_reduction("target_min2"), &g, target_net);
  const auto q = pair.q(State(s), a);
  bool some_pair = false;
  for (int64_t i = 0; i < target.size(0); ++i)
    for (int64_t j = i + 1; j < target.size(0); ++j)
      some_pair = some_pair || torch::allclose(q, torch::min(target[i], target[j]), 1e-6, 1e-7);
  EXPECT_TRUE(some_pair);
  // A target reduction without a target ensemble is an error, not the online one in disguise.
  EXPECT_THROW(EnsembleCritic(nets.critic, parse_critic_reduction("target_mean"), &g), std::invalid_argument);
  for (const char* text : {"target_mean", "target_min", "target_max", "target_min2", "target_lcb(1)"})
    EXPECT_EQ(to_string(parse_critic_reduction(text)), text);
  EXPECT_FALSE(parse_critic_reduction("target_min2") == parse_critic_reduction("min2"));
  for (const char* bad : {"target_", "target_target_mean", "target", "targetmean"})
    EXPECT_THROW(parse_critic_reduction(bad), std::invalid_argument) << bad;
}

TEST(SearchAdapters, SearchWithRealModulesIsSeededAndPicksACandidate) {
  Nets nets(true);
  EnsembleCritic critic(nets.critic);
  ExpoSampler sampler(nets.flow, nets.edit, ExpoProposal::Edited);
  DynamicsWorldModel world(nets.dynamics);
  SearchParams p;
  p.n = 4, p.k = 2, p.depth = 2, p.beam = 2, p.n_leaf = 3;
  const TreeSearch search(p, {&sampler, &world, &critic, nullptr});
  const State roots(torch::randn({3, S}));
  auto g1 = generator(9), g2 = generator(9);
  const auto r1 = search.search(roots, g1), r2 = search.search(roots, g2);
  EXPECT_TRUE(torch::equal(r1.action, r2.action));
  EXPECT_TRUE(torch::equal(r1.scores, r2.scores));
  for (int64_t b = 0; b < 3; ++b) {
    EXPECT_TRUE(torch::equal(r1.action[b], r1.candidates[b][r1.index[b]]));
  }
  EXPECT_FALSE(torch::isnan(r1.scores).any().item<bool>());
}

}  // namespace
}  // namespace qwm::search
