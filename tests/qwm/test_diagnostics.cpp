// qwm diagnose on a toy whose critic overrates one action by construction, the tree of one of its
// decisions by hand (--tree), the paired interval of qwm eval --compare-search by hand, and
// compare_search on a small reach1d run.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <filesystem>

#include "envs/experts/expert.h"
#include "qwm/diagnostics.h"
#include "qwm/diagnostics_tree.h"
#include "qwm/evaluator.h"
#include "qwm/qwm_policy.h"
#include "qwm/reach_demos.h"
#include "qwm/trainer.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

// reach1d (x' = clip(x + 0.2 a), goal g, state [x, g]) with hand-written pieces: the policy is the
// expert, the sampler proposes {-0.9, +1}, and the critic scores 1 - |x + 0.2 a - g|, plus `bonus`
// for the action -0.9 right of the origin (x > 0): the overrated action when bonus > 0, which the
// expert never picks exactly.
class ToyReachAgent : public Agent {
 public:
  explicit ToyReachAgent(double bonus) : bonus_(bonus), sampler_(this), critic_(this) {}

  std::string kind() const override { return "toy"; }
  torch::Tensor act(const torch::Tensor& obs, ActMode) override {
    return ((obs.select(1, 1) - obs.select(1, 0)) / 0.2).clamp(-1, 1).unsqueeze(1);
  }
  torch::Tensor q(const torch::Tensor& s, const torch::Tensor& a) const {
    const auto x = s.select(1, 0), g = s.select(1, 1), u = a.select(1, 0).to(s.dtype());
    return 1 - (x + 0.2 * u - g).abs() + bonus_ * (((u + 0.9).abs() < 1e-6) & (x > 0)).to(s.dtype());
  }
  search::Critic::Estimate q_estimate(const torch::Tensor& obs, const torch::Tensor& actions) override {
    const auto value = q(obs, actions);
    return {value, torch::zeros_like(value)};
  }
  Metrics update(const Batch&, int64_t) override { return {}; }
  Metrics update_critic(const Batch&) override { return {}; }
  Metrics update_policy(const Batch&) override { return {}; }
  torch::Tensor td_target(const Batch& b) override { return b.rewards; }
  search::ActionSampler& search_sampler() override { return sampler_; }
  search::Critic& search_critic() override { return critic_; }
  void save(torch::serialize::OutputArchive&) const override {}
  void load(torch::serialize::InputArchive&) override {}
  void export_policy(const std::string&, const ExportMetadata&) override {}
  std::vector<torch::Tensor> network_tensors() override { return {}; }
  const torch::Device& device() const override { return device_; }
  at::Generator& generator() override { return generator_; }

 private:
  struct Sampler : search::ActionSampler {
    explicit Sampler(ToyReachAgent*) {}
    torch::Tensor sample(const search::State& s, int64_t n, at::Generator&) override {
      auto table = torch::tensor({-0.9f, 1.0f}).repeat((n + 1) / 2).narrow(0, 0, n);
      return table.view({1, n, 1}).expand({s.batch_size(), n, 1}).contiguous();
    }
  };
  struct ToyCritic : search::Critic {
    explicit ToyCritic(ToyReachAgent* agent) : agent_(agent) {}
    torch::Tensor q(const search::State& s, const torch::Tensor& a) override { return agent_->q(s[0], a); }
    ToyReachAgent* agent_;
  };
  double bonus_;
  Sampler sampler_;
  ToyCritic critic_;
  torch::Device device_{torch::kCPU};
  at::Generator generator_ = at::detail::createCPUGenerator(0);
};

// The exact dynamics of reach1d, optionally off by `bias` on x.
struct ReachWorldModel : search::WorldModel {
  double bias = 0;
  search::State step(const search::State& s, const torch::Tensor& a, int64_t k, at::Generator&) override {
    auto next = s[0].clone();
    next.select(1, 0).copy_((s[0].select(1, 0) + 0.2 * a.select(1, 0).clamp(-1, 1)).clamp(-1, 1) + bias);
    return search::State(next.unsqueeze(1).expand({next.size(0), k, next.size(1)}).contiguous());
  }
  bool is_deterministic() const override { return true; }
};

DiagnoseReport diagnose_toy(double bonus, ReachWorldModel& world) {
  ToyReachAgent agent(bonus);
  search::SearchParams params;
  params.n = 3, params.depth = 0, params.anchor = true;
  QwmPolicy policy(agent, params, SearchAt::Eval, nullptr);
  DiagnoseOptions options;
  options.eval.episodes = 20;
  options.wm_depth = 2;
  return diagnose(policy, [] { return make_task_env("reach1d", 30); }, {}, &world, options);
}

TEST(Diagnose, FlagsACriticThatOverratesOneAction) {
  ReachWorldModel world;
  const auto overrated = diagnose_toy(2.0, world);
  const DiagnoseOptions options;
  const auto summary = overrated.summary(options);
  ASSERT_FALSE(overrated.decisions.empty());
  // Every decision sees the policy's action first, then the sampled -0.9 and +1.
  for (const auto& d : overrated.decisions) {
    ASSERT_EQ(d.candidates.size(), 3u);
    EXPECT_EQ(d.candidates[0], d.policy_action);
    EXPECT_NEAR(d.candidates[1][0], -0.9, 1e-6);
    EXPECT_EQ(d.overrode, d.chosen != 0 && d.action != d.policy_action);
    // Where the bonus applies the search takes -0.9; elsewhere it keeps the expert's action.
    EXPECT_EQ(d.overrode, std::abs(d.action[0] + 0.9) < 1e-6);
  }
  EXPECT_GT(summary["override_rate"].get<double>(), 0.3);
  EXPECT_GT(summary["overestimation"]["gap"].get<double>(), 1.0);
  ASSERT_GE(summary["flags"].size(), 1u);
  EXPECT_NE(summary["flags"][0].get<std::string>().find("overrated overrides"), std::string::npos);

  // The honest critic never prefers a candidate over the exact expert: no overrides, no flag.
  const auto honest = diagnose_toy(0.0, world);
  const auto honest_summary = honest.summary(options);
  EXPECT_EQ(honest_summary["overrides"].get<size_t>(), 0u);
  EXPECT_TRUE(honest_summary["flags"].empty());
  EXPECT_EQ(honest.eval.success_rate, 1.0);
  EXPECT_LT(overrated.eval.success_rate, 0.9);  // right of the origin it walks away from goals on the right
  // The realised return of the first decision of a successful episode of length T is gamma^(T-1).
  const auto& first = honest.decisions.front();
  int length = 0;
  for (const auto& d : honest.decisions) length += d.episode == first.episode ? 1 : 0;
  EXPECT_NEAR(first.realised_return, std::pow(options.gamma, length - 1), 1e-9);
}

TEST(Diagnose, WorldModelErrorAlongTheExecutedTrajectory) {
  ReachWorldModel exact, biased;
  biased.bias = 0.05;
  const auto good = diagnose_toy(0.0, exact), bad = diagnose_toy(0.0, biased);
  ASSERT_EQ(good.wm_mse.size(), 2u);
  EXPECT_LT(good.wm_mse[0], 1e-12);  // exact dynamics
  EXPECT_GT(good.copy_mse[0], 1e-4);   // the point moves
  EXPECT_GT(good.wm_pairs[0], good.wm_pairs[1]);
  // A bias of 0.05 on x per step: the d-step error on x is 0.05 d (clipping aside), i.e. a mean
  // squared error per dimension of at most (0.05 d)^2 / 2 (two state dimensions).
  EXPECT_GT(bad.wm_mse[1], bad.wm_mse[0]);
  EXPECT_LE(bad.wm_mse[0], 0.05 * 0.05 / 2 + 1e-9);
  const DiagnoseOptions options;
  EXPECT_TRUE(good.summary(options)["flags"].empty());
}

// --tree on the toy: N 2 (the candidates -0.9 and +1), K 1, D 1, N_leaf 2, lambda 0.5, so each root
// action scores Q(s, a) + 0.5 mean(Q(s', -0.9), Q(s', +1)) with s' = clip(x + 0.2 a). The traced
// decision is the one the episode really executes at that step.
TEST(DiagnoseTree, TheTreeOfOneDecisionOfTheEpisodeByHand) {
  ToyReachAgent agent(0.0);
  search::SearchParams params;
  params.n = 2, params.k = 1, params.depth = 1, params.beam = 1, params.n_leaf = 2, params.lambda = 0.5;
  QwmPolicy policy(agent, params, SearchAt::Eval, std::make_shared<ReachWorldModel>());
  const EnvFactory make_env = [] { return make_task_env("reach1d", 30); };
  EvalOptions eval;  // the episode of seed 5, as qwm eval --seed 5 --episodes 1 plays it
  eval.episodes = 1, eval.parallel = 1, eval.seed = 5;
  std::vector<double> played;
  agent.generator().set_current_seed(eval.seed);
  run_episodes(make_env, {}, eval, [&](const torch::Tensor& states, const std::vector<int>& episodes) {
    const auto action = policy.act(states, ActMode::Eval, {episodes.begin(), episodes.end()});
    played.push_back(action[0][0].item<double>());
    return action;
  });
  TreeDiagnoseOptions options;
  options.seed = 5, options.step = 2;
  const auto diagnosis = diagnose_tree(policy, make_env, {}, options);
  ASSERT_GT(played.size(), 2u);
  ASSERT_EQ(diagnosis.executed_action.size(), 1u);
  EXPECT_DOUBLE_EQ(diagnosis.executed_action[0], played[2]);
  const auto& tree = diagnosis.tree;
  ASSERT_EQ(tree.nodes.size(), 9u);  // the root; per root action: it, its next state, 2 leaf actions
  const double x = tree.nodes[0].state[0], g = tree.nodes[0].state[1];
  const auto q = [&](double at, double a) { return 1 - std::abs(at + 0.2 * a - g); };
  std::vector<double> expected;
  for (double a : {-0.9, 1.0}) {
    const double next = std::clamp(x + 0.2 * a, -1.0, 1.0);
    expected.push_back(q(x, a) + 0.5 * (q(next, -0.9) + q(next, 1.0)) / 2);
  }
  EXPECT_NEAR(*tree.nodes[1].backed_up, expected[0], 1e-5);
  EXPECT_NEAR(*tree.nodes[2].backed_up, expected[1], 1e-5);
  EXPECT_EQ(tree.chosen_root, expected[1] > expected[0] ? 1 : 0);
  const auto json = tree_to_json(diagnosis);
  EXPECT_DOUBLE_EQ(json["chosen_action"][0].get<double>(), played[2]);
  EXPECT_EQ(json["nodes"].size(), 9u);
  EXPECT_EQ(json["chosen_path"].size(), 3u);  // the root, the chosen action, its next state
  options.step = 1000;
  EXPECT_THROW(diagnose_tree(policy, make_env, {}, options), std::invalid_argument);
  QwmPolicy off(agent, params, SearchAt::None, std::make_shared<ReachWorldModel>());
  EXPECT_THROW(diagnose_tree(off, make_env, {}, TreeDiagnoseOptions{}), std::invalid_argument);
}

// Newcombe's paired interval by hand: 10 episodes won only with the search. The Wilson bounds are
// 10 / (10 + z^2) = 0.72246 (10 of 10) and z^2 / (10 + z^2) = 0.27754 (0 of 10), phi = 0 (a margin
// is empty): low = 1 - sqrt(0.27754^2 + 0.27754^2) = 0.60750, high = 1.
TEST(CompareSearch, PairedIntervalByHand) {
  const std::vector<int> on(10, 1), off(10, 0);
  const auto d = paired_difference(on, off);
  EXPECT_EQ(d.first_only, 10);
  EXPECT_DOUBLE_EQ(d.difference, 1.0);
  EXPECT_NEAR(d.low, 0.60750, 1e-4);
  EXPECT_DOUBLE_EQ(d.high, 1.0);
  // The same episodes both ways: difference 0, an interval around it that shrinks with n.
  std::vector<int> mixed;
  for (int i = 0; i < 40; ++i) mixed.push_back(i % 3 == 0);
  const auto same = paired_difference(mixed, mixed);
  EXPECT_EQ(same.difference, 0.0);
  EXPECT_LT(same.low, 0.0);
  EXPECT_GT(same.high, 0.0);
  // Swapping the arms mirrors the interval.
  std::vector<int> other = mixed;
  other[1] = 1, other[2] = 1, other[3] = 0;
  const auto forward = paired_difference(other, mixed), backward = paired_difference(mixed, other);
  EXPECT_NEAR(forward.difference, -backward.difference, 1e-12);
  EXPECT_NEAR(forward.low, -backward.high, 1e-12);
  EXPECT_THROW(paired_difference({1, 0}, {1}), std::invalid_argument);
  EXPECT_THROW(paired_difference({}, {}), std::invalid_argument);
}

TEST(CompareSearch, OnAndOffPlayTheSameEpisodes) {
  auto config = load_run_config({std::string(QWM_SOURCE_DIR) + "/configs/reach1d/rlpd.yaml"}, {});
  config.name = "compare";
  config.runs_dir = ::testing::TempDir() + "qwm_compare_runs";
  config.train.progress = false;
  config.train.env_steps = 200;
  config.train.start_steps = 50;
  config.train.eval_every = 0;
  config.train.eval_episodes = 2;
  fs::remove_all(fs::path(config.runs_dir) / config.name);
  TrainOptions options;
  options.demos = reach_expert_demos(5, 100).transitions;
  const auto summary = train(config, options);
  EvalRunOptions eval;
  eval.eval.episodes = 12;
  eval.overrides = {"search.depth=0", "search.n=4"};  // best-of-4 by Q needs no world model
  const auto c = compare_search(summary.run_dir, eval,
                                {{}, {"search.anchor=true", "search.margin=1"}, {"search.at=none"}});
  ASSERT_EQ(c.variants.size(), 3u);
  for (const auto& v : c.variants) {
    const auto& d = v.difference;
    EXPECT_EQ(v.on.episodes, 12);
    EXPECT_EQ(d.both + d.first_only + d.second_only + d.neither, 12);
    EXPECT_NEAR(d.difference, v.on.success_rate - c.off.success_rate, 1e-12);
    EXPECT_LE(d.low, d.difference);
    EXPECT_GE(d.high, d.difference);
  }
  // Each arm is exactly qwm eval on the same seeds.
  eval.search = "off";
  EXPECT_EQ(evaluate_run(summary.run_dir, eval).episode_success, c.off.episode_success);
  eval.search = "on";
  EXPECT_EQ(evaluate_run(summary.run_dir, eval).episode_success, c.variants[0].on.episode_success);
  // A variant with search.at=none acts without the search: the off arm again, episode for episode.
  EXPECT_TRUE(c.variants[0].searched);
  EXPECT_FALSE(c.variants[2].searched);
  EXPECT_EQ(c.variants[2].on.episode_success, c.off.episode_success);
  EXPECT_EQ(c.variants[2].on.mean_length, c.off.mean_length);
}

}  // namespace
}  // namespace qwm
