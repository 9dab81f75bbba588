// TreeSearch against ReferenceSearch and against answers computed by hand, on the toys of
// toy_models.h.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "search/aggregate.h"
#include "search/reference_search.h"
#include "search/tree_search.h"
#include "toy_models.h"

namespace qwm::search {
namespace {

using toy::make_generator;

const std::vector<Aggregation> kAggregations{Aggregation::max(), Aggregation::mean(),
                                             Aggregation::min(), Aggregation::softmax(2.5),
                                             Aggregation::logsumexp(3.0)};
const std::vector<Combine> kCombines{Combine::Sum, Combine::Mean, Combine::Weighted};

struct Toys {
  toy::TableSampler sampler;
  toy::LinearWorldModel world;
  toy::GoalCritic goal_critic;
  toy::WavyCritic wavy_critic;
  toy::ToyReward reward;

  SearchModels models(bool wavy, bool with_reward) {
    return {&sampler, &world, wavy ? static_cast<Critic*>(&wavy_critic) : &goal_critic,
            with_reward ? &reward : nullptr};
  }
};

// Largest |a - b|, where NaN against NaN counts as equal and NaN against a number gives NaN
// (which fails every comparison).
double gap_of(const torch::Tensor& a, const torch::Tensor& b) {
  const auto both_nan = torch::isnan(a) & torch::isnan(b);
  const auto diff = (a - b).abs();
  return torch::where(both_nan, torch::zeros_like(diff), diff).max().item<double>();
}

void expect_same(const SearchResult& batched, const SearchResult& reference,
                 const std::string& label) {
  ASSERT_EQ(batched.scores.sizes(), reference.scores.sizes()) << label;
  EXPECT_LT(gap_of(batched.scores, reference.scores), 1e-9)
      << label << "\nbatched " << batched.scores << "\nreference " << reference.scores;
  EXPECT_LT(gap_of(batched.q, reference.q), 1e-12) << label;
  EXPECT_TRUE(torch::equal(batched.all_nan, reference.all_nan)) << label;
  EXPECT_TRUE(torch::equal(batched.index, reference.index)) << label;
  EXPECT_TRUE(torch::allclose(batched.action, reference.action)) << label;
}

SearchResult run_batched(const SearchParams& p, const SearchModels& m, const State& root) {
  auto generator = make_generator(7);
  return TreeSearch(p, m).search(root, generator);
}
SearchResult run_reference(const SearchParams& p, const SearchModels& m, const State& root) {
  auto generator = make_generator(7);
  return ReferenceSearch(p, m).search(root, generator);
}

std::string describe(const SearchParams& p, bool wavy, bool reward) {
  return "N=" + std::to_string(p.n) + " K=" + std::to_string(p.k) + " D=" +
         std::to_string(p.depth) + " J=" + std::to_string(p.beam) + " node=" +
         to_string(p.agg_node) + " leaf=" + to_string(p.agg_leaf) + " branch=" +
         to_string(p.agg_branch) + " combine=" + to_string(p.combine) +
         (wavy ? " wavy-Q" : " goal-Q") + (reward ? " reward" : "");
}

TEST(TreeSearch, FullTreeEqualsNodeByNodeRecursion) {
  Toys toys;
  const State root(toy::root_states(2));
  for (int64_t k : {1, 2}) {
    toys.world.deterministic = k == 1;
    for (Combine combine : kCombines) {
      for (size_t i = 0; i < kAggregations.size(); ++i) {
        SearchParams p;
        p.n = 3, p.k = k, p.depth = 3, p.beam = 0, p.n_leaf = 2, p.lambda = 0.7;
        p.combine = combine, p.alpha = 0.3;
        // Every mode at every place: rotate so node, leaf and branch use different modes.
        p.agg_node = kAggregations[i];
        p.agg_leaf = kAggregations[(i + 1) % kAggregations.size()];
        p.agg_branch = kAggregations[(i + 2) % kAggregations.size()];
        for (bool wavy : {false, true}) {
          const bool reward = wavy;
          const auto label = describe(p, wavy, reward);
          expect_same(run_batched(p, toys.models(wavy, reward), root),
                      run_reference(p, toys.models(wavy, reward), root), label);
        }
      }
    }
  }
}

TEST(TreeSearch, BeamEqualsPathEnumeratingReference) {
  Toys toys;
  const State root(toy::root_states(2));
  const int64_t n = 3, depth = 3;
  for (int64_t k : {1, 3}) {
    toys.world.deterministic = k == 1;
    for (int64_t beam : {int64_t{1}, int64_t{2}, n, n * n /* N^(D-1) */}) {
      for (Combine combine : kCombines) {
        for (size_t i = 0; i < kAggregations.size(); ++i) {
          SearchParams p;
          p.n = n, p.k = k, p.depth = depth, p.beam = beam, p.n_leaf = 2, p.lambda = 0.6;
          p.combine = combine, p.alpha = 0.7;
          p.agg_node = kAggregations[i];
          p.agg_leaf = kAggregations[(i + 3) % kAggregations.size()];
          p.agg_branch = kAggregations[(i + 1) % kAggregations.size()];
          const bool wavy = (i + beam) % 2 == 1, reward = i % 2 == 0;
          const auto label = describe(p, wavy, reward);
          expect_same(run_batched(p, toys.models(wavy, reward), root),
                      run_reference(p, toys.models(wavy, reward), root), label);
        }
      }
    }
  }
}

TEST(TreeSearch, FullTreeAndBeamAgreeAtDepthOne) {
  // Both are combine(Q_0, r_0 + agg_branch lambda agg_leaf Q(s_1, .)); they apply lambda before
  // respectively after agg_branch, which is the same for max, mean and min (positively
  // homogeneous), so the beta aggregations are left out at the branch.
  Toys toys;
  toys.world.deterministic = false;
  const State root(toy::root_states(3));
  for (int64_t beam : {1, 2, 5, 100}) {
    for (Combine combine : kCombines) {
      for (const auto& branch : {Aggregation::max(), Aggregation::mean(), Aggregation::min()}) {
        for (const auto& other : kAggregations) {
          SearchParams p;
          p.n = 4, p.k = 3, p.depth = 1, p.beam = beam, p.n_leaf = 3, p.lambda = 0.4;
          p.combine = combine, p.agg_branch = branch, p.agg_leaf = other, p.agg_node = other;
          auto full = p;
          full.beam = 0;
          expect_same(run_batched(p, toys.models(true, true), root),
                      run_batched(full, toys.models(true, true), root), describe(p, true, true));
        }
      }
    }
  }
}

TEST(TreeSearch, BeamOfOneIsTheGreedyPath) {
  // J = 1, K = 1, max, sum, r = 0: Q(s0,a0) + sum_d lambda^d max_a Q(s_d, a) + lambda^D
  // agg_leaf Q(s_D, .), with s_{d+1} = s_d + argmax action, computed here by hand.
  Toys toys;
  SearchParams p;
  p.n = 4, p.k = 1, p.depth = 3, p.beam = 1, p.n_leaf = 5, p.lambda = 0.5;
  p.agg_node = p.agg_branch = Aggregation::max();
  p.agg_leaf = Aggregation::mean();
  const auto s0 = toy::root_states(1);
  auto generator = make_generator(0);
  for (bool wavy : {false, true}) {
    Critic& critic = wavy ? static_cast<Critic&>(toys.wavy_critic) : toys.goal_critic;
    const auto result = run_batched(p, toys.models(wavy, false), State(s0));
    const auto roots = toys.sampler.sample(State(s0), p.n, generator)[0];
    for (int64_t i = 0; i < p.n; ++i) {
      auto s = s0.clone();
      auto a = roots[i].unsqueeze(0);
      double expected = critic.q(State(s), a).item<double>();
      for (int64_t d = 1; d <= p.depth; ++d) {
        s = s + a;  // s_d
        const auto candidates = toys.sampler.sample(State(s), d < p.depth ? p.n : p.n_leaf,
                                                    generator)[0];
        const auto q = critic.q(State(s.expand({candidates.size(0), 2})), candidates);
        const double discount = std::pow(p.lambda, d);
        if (d < p.depth) {
          const int64_t best = q.argmax().item<int64_t>();
          expected += discount * q[best].item<double>();
          a = candidates[best].unsqueeze(0);
        } else {
          expected += discount * q.mean().item<double>();
        }
      }
      EXPECT_NEAR(result.scores[0][i].item<double>(), expected, 1e-12) << "root " << i;
    }
  }
}

TEST(TreeSearch, LambdaZeroIsBestOfNByQ) {
  Toys toys;
  toys.world.deterministic = false;
  const State root(toy::root_states(4));
  for (int64_t beam : {0, 1, 3}) {
    SearchParams p;
    p.n = 5, p.k = 2, p.depth = 2, p.beam = beam, p.lambda = 0.0, p.n_leaf = 2;
    const auto result = run_batched(p, toys.models(true, false), root);
    EXPECT_TRUE(torch::equal(result.index, result.q.argmax(1))) << "J=" << beam;
    EXPECT_TRUE(torch::allclose(result.scores, result.q));  // combine sum: Q + 0
    p.depth = 0;  // D = 0 is the same baseline
    EXPECT_TRUE(torch::equal(run_batched(p, toys.models(true, false), root).index,
                             result.q.argmax(1)));
  }
}

// Search with V (the awr baseline): the root's own V(s_0) ties every candidate, so with D = 1 and
// s_1 = s_0 + a the search picks the action whose predicted state is worth most: the argmin of
// |s_0 + a - g|.
TEST(TreeSearch, SearchWithVRanksRootActionsByTheirPredictedStates) {
  Toys toys;
  toy::GoalValue value;
  const State root(toy::root_states(4));
  SearchParams p;
  p.n = 6, p.k = 1, p.depth = 1, p.beam = 1, p.n_leaf = 2, p.lambda = 0.5;
  const auto result = run_batched(p, {&toys.sampler, &toys.world, &value, nullptr}, root);
  EXPECT_TRUE(torch::allclose(result.q, result.q.select(1, 0).unsqueeze(1).expand_as(result.q)));
  // The goal Q at the root is -|s_0 + a - g|^2 for the same candidates.
  const auto by_q = run_batched(p, toys.models(false, false), root);
  EXPECT_TRUE(torch::equal(result.index, by_q.q.argmax(1)));
}

TEST(TreeSearch, BatchOfEnvsEqualsSeparateCalls) {
  Toys toys;
  toys.world.deterministic = false;
  const auto states = toy::root_states(5);
  for (int64_t beam : {0, 2}) {
    SearchParams p;
    p.n = 3, p.k = 2, p.depth = 2, p.beam = beam, p.n_leaf = 3, p.lambda = 0.5;
    const auto together = run_batched(p, toys.models(true, true), State(states));
    for (int64_t b = 0; b < states.size(0); ++b) {
      const auto alone = run_batched(p, toys.models(true, true), State(states.slice(0, b, b + 1)));
      EXPECT_TRUE(torch::allclose(together.scores[b], alone.scores[0], 0, 1e-12));
      EXPECT_EQ(together.index[b].item<int64_t>(), alone.index[0].item<int64_t>());
      EXPECT_TRUE(torch::equal(together.action[b], alone.action[0]));
    }
  }
}

TEST(TreeSearch, DeterministicCollapseEqualsNoCollapse) {
  Toys toys;
  const State root(toy::root_states(3));
  for (int64_t beam : {0, 1, 4}) {
    SearchParams p;
    p.n = 3, p.k = 3, p.depth = 3, p.beam = beam, p.n_leaf = 2;
    p.collapse_deterministic = true;
    toys.world.rows = 0;
    const auto collapsed = run_batched(p, toys.models(true, true), root);
    const auto collapsed_rows = toys.world.rows;
    p.collapse_deterministic = false;
    toys.world.rows = 0;
    const auto full = run_batched(p, toys.models(true, true), root);
    EXPECT_TRUE(torch::equal(collapsed.scores, full.scores)) << "J=" << beam;
    EXPECT_TRUE(torch::equal(collapsed.action, full.action));
    EXPECT_EQ(toys.world.rows, collapsed_rows * p.k);  // K times fewer world-model rows
  }
}

TEST(TreeSearch, PixelStatePassesThrough) {
  Toys toys;
  toys.world.deterministic = false;
  const auto states = toy::root_states(3);
  for (int64_t beam : {0, 2}) {
    SearchParams p;
    p.n = 3, p.k = 2, p.depth = 2, p.beam = beam, p.n_leaf = 2;
    const auto vector_result = run_batched(p, toys.models(true, true), State(states));
    const auto pixel_result = run_batched(p, toys.models(true, true), toy::pixel_state(states));
    EXPECT_TRUE(torch::allclose(vector_result.scores, pixel_result.scores, 0, 1e-12));
    EXPECT_TRUE(torch::equal(vector_result.index, pixel_result.index));
    expect_same(pixel_result, run_reference(p, toys.models(true, true), toy::pixel_state(states)),
                "pixel J=" + std::to_string(beam));
  }
}

TEST(TreeSearch, OneCallPerNetworkAndDepth) {
  Toys toys;
  const State root(toy::root_states(4));
  for (int64_t beam : {0, 2}) {
    SearchParams p;
    p.n = 3, p.k = 2, p.depth = 3, p.beam = beam, p.n_leaf = 2;
    toys.sampler.calls = toys.world.calls = toys.wavy_critic.calls = toys.reward.calls = 0;
    run_batched(p, toys.models(true, true), root);
    EXPECT_EQ(toys.sampler.calls, p.depth + 1);
    EXPECT_EQ(toys.world.calls, p.depth);
    EXPECT_EQ(toys.wavy_critic.calls, p.depth + 1);
    EXPECT_EQ(toys.reward.calls, p.depth);  // root and inner layers; no reward at the leaves
  }
}

TEST(TreeSearch, SameSeedSameActionOtherSeedOtherCandidates) {
  toy::NoisySampler sampler;
  toy::LinearWorldModel world;
  world.use_generator = true;
  toy::WavyCritic critic;
  const SearchModels models{&sampler, &world, &critic, nullptr};
  SearchParams p;
  p.n = 4, p.k = 3, p.depth = 2, p.beam = 2, p.n_leaf = 3;
  p.select = Selection::softmax(0.5);
  const TreeSearch search(p, models);
  const State root(toy::root_states(6));
  auto g1 = make_generator(11), g2 = make_generator(11), g3 = make_generator(12);
  const auto a = search.search(root, g1), b = search.search(root, g2), c = search.search(root, g3);
  EXPECT_TRUE(torch::equal(a.action, b.action));
  EXPECT_TRUE(torch::equal(a.scores, b.scores));
  EXPECT_FALSE(torch::equal(a.candidates, c.candidates));
}

TEST(TreeSearch, SoftmaxSelectionFollowsTheScores) {
  // Scores 0, 1 and NaN with temperature 1: P = (1, e) / (1 + e); NaN never drawn.
  const auto scores = torch::tensor({0.0, 1.0, std::numeric_limits<double>::quiet_NaN()},
                                    toy::options())
                          .unsqueeze(0)
                          .expand({20000, 3})
                          .contiguous();
  auto generator = make_generator(3);
  const auto chosen = select_root(scores, Selection::softmax(1.0), generator);
  EXPECT_EQ((chosen == 2).sum().item<int64_t>(), 0);
  const double share = (chosen == 1).to(torch::kDouble).mean().item<double>();
  EXPECT_NEAR(share, std::exp(1.0) / (1.0 + std::exp(1.0)), 0.015);
  // A tiny temperature is the argmax.
  const auto cold = select_root(scores, Selection::softmax(1e-6), generator);
  EXPECT_EQ((cold == 1).sum().item<int64_t>(), 20000);
}

TEST(TreeSearch, NaNScoresNeverWin) {
  Toys toys;
  // Fixed candidates and Q = NaN wherever s0 + a0 > 0.32: the subtree of root action
  // (-0.5, 0) never gets there (s0 <= 0.2), the subtrees of the others do.
  toys.sampler.table = {{0.3, 0.1}, {-0.5, 0.0}, {-0.2, 0.2}, {0.1, -0.3}};
  struct PositionNaNCritic : Critic {
    Critic* inner;
    double threshold;
    torch::Tensor q(const State& s, const torch::Tensor& a) override {
      const auto q = inner->q(s, a);
      const auto x = toy::effective(s).select(1, 0) + a.select(1, 0);
      return torch::where(x > threshold,
                          torch::full_like(q, std::numeric_limits<double>::quiet_NaN()), q);
    }
  } critic;
  critic.inner = &toys.wavy_critic;
  const State root(toy::root_states(3));
  for (int64_t beam : {0, 1, 3}) {
    SearchParams p;
    p.n = 4, p.k = 1, p.depth = 2, p.beam = beam, p.n_leaf = 2;
    const SearchModels models{&toys.sampler, &toys.world, &critic, nullptr};
    critic.threshold = 0.32;
    const auto result = run_batched(p, models, root);
    expect_same(result, run_reference(p, models, root), "NaN J=" + std::to_string(beam));
    const auto nan = torch::isnan(result.scores);
    ASSERT_TRUE(nan.any().item<bool>()) << "the toy must produce some NaN scores";
    for (int64_t b = 0; b < 3; ++b) {
      ASSERT_FALSE(nan[b][1].item<bool>()) << result.scores;
      EXPECT_FALSE(nan[b][result.index[b]].item<bool>()) << result.scores;
      EXPECT_FALSE(result.all_nan[b].item<bool>());
    }
    // Every Q NaN: every score NaN, the first candidate is taken and the env is flagged.
    critic.threshold = -100.0;
    const auto all_nan = run_batched(p, models, root);
    EXPECT_TRUE(torch::isnan(all_nan.scores).all().item<bool>());
    EXPECT_TRUE(all_nan.all_nan.all().item<bool>());
    EXPECT_TRUE(torch::equal(all_nan.index, torch::zeros({3}, torch::kLong)));
    EXPECT_TRUE(torch::equal(all_nan.action, all_nan.candidates.select(1, 0)));
  }
}

TEST(TreeSearch, BadParametersAndModelsAreClearErrors) {
  Toys toys;
  SearchParams p;
  p.n = 0;
  EXPECT_THROW(TreeSearch(p, toys.models(false, false)), std::invalid_argument);
  p = SearchParams{};
  p.depth = -1;
  EXPECT_THROW(TreeSearch(p, toys.models(false, false)), std::invalid_argument);
  p = SearchParams{};
  p.lambda = -0.1;
  EXPECT_THROW(ReferenceSearch(p, toys.models(false, false)), std::invalid_argument);
  EXPECT_THROW(parse_aggregation("median"), std::invalid_argument);
  SearchModels missing = toys.models(false, false);
  missing.critic = nullptr;
  EXPECT_THROW(TreeSearch(SearchParams{}, missing), std::invalid_argument);
  // A sampler that returns the wrong count is reported, not silently reshaped.
  struct ShortSampler : ActionSampler {
    torch::Tensor sample(const State& s, int64_t n, at::Generator&) override {
      return torch::zeros({s.batch_size(), n - 1, 2}, toy::options());
    }
  } short_sampler;
  SearchModels bad = toys.models(false, false);
  bad.sampler = &short_sampler;
  auto generator = make_generator(0);
  EXPECT_THROW(TreeSearch(SearchParams{}, bad).search(State(toy::root_states(1)), generator),
               std::runtime_error);
}

// The worked example of docs/search.md: 1-D in spirit (both components equal), candidates
// {-1, +1} at every state, s' = s + a, Q = -|s + a - g|^2 with g = (2, 2), s0 = 0, N = 2, K = 1,
// D = 2, J = 1, N_leaf = 2, agg_leaf = mean, lambda = 0.5. Per component (x2 for two dims):
// a0 = +1: Q0 = -1, s1 = 1, best a1 = +1 (Q 0), s2 = 2, leaf mean -1 -> -1 + 0.5*0 + 0.25*(-1).
// a0 = -1: Q0 = -9, s1 = -1, best a1 = +1 (Q -4), s2 = 0, leaf mean -5 -> -9 - 2 - 1.25.
TEST(TreeSearch, WorkedExampleOfTheDocs) {
  Toys toys;
  toys.sampler.table = {{-1.0, -1.0}, {1.0, 1.0}};
  toys.goal_critic.goal = {2.0, 2.0};
  SearchParams p;
  p.n = 2, p.k = 1, p.depth = 2, p.beam = 1, p.n_leaf = 2, p.lambda = 0.5;
  const State root(torch::zeros({1, 2}, toy::options()));
  for (int64_t beam : {1, 0}) {  // the full tree gives the same numbers here
    p.beam = beam;
    p.combine = Combine::Sum;
    auto result = run_batched(p, toys.models(false, false), root);
    EXPECT_NEAR(result.scores[0][0].item<double>(), 2 * -12.25, 1e-12);
    EXPECT_NEAR(result.scores[0][1].item<double>(), 2 * -1.25, 1e-12);
    EXPECT_NEAR(result.q[0][0].item<double>(), 2 * -9.0, 1e-12);
    EXPECT_NEAR(result.q[0][1].item<double>(), 2 * -1.0, 1e-12);
    EXPECT_EQ(result.index[0].item<int64_t>(), 1);
    // combine = mean halves at every level of the recursion, so the full tree and the beam part:
    // beam (Q0 + G) / 2; full tree V(1) = (V_Q + V_r) / 2 inside, then (Q0 + lambda V(1)) / 2.
    p.combine = Combine::Mean;
    result = run_batched(p, toys.models(false, false), root);
    EXPECT_NEAR(result.scores[0][0].item<double>(), 2 * (beam == 1 ? -6.125 : -5.3125), 1e-12);
    EXPECT_NEAR(result.scores[0][1].item<double>(), 2 * (beam == 1 ? -0.625 : -0.5625), 1e-12);
  }
}

}  // namespace
}  // namespace qwm::search

namespace qwm::search {
namespace {

// The goal critic with a fixed ensemble spread, and optionally a NaN Q for the action (0, 0).
struct SpreadCritic : toy::GoalCritic {
  double spread = 0.5;
  bool nan_at_origin = false;
  torch::Tensor q(const State& states, const torch::Tensor& a) override {
    auto q = toy::GoalCritic::q(states, a);
    if (nan_at_origin) q = torch::where(a.abs().sum(1) == 0, torch::full_like(q, std::nan("")), q);
    return q;
  }
  Estimate q_with_spread(const State& states, const torch::Tensor& a) override {
    const auto value = q(states, a);
    return {value, torch::full_like(value, spread)};
  }
};

// The safe search by hand: s0 = 0, goal (0.7, -0.4), anchor (0, 0) with Q = -(0.49 + 0.16) =
// -0.65, sampled candidates {(0.7, -0.4) with Q = 0, (-1, -1) with Q = -5.85}. The best beats the
// anchor by 0.65; with spread 0.5 everywhere the gate's threshold is margin * 0.5 * sqrt(2).
TEST(TreeSearch, AnchorIsCandidateZeroAndTheMarginGatesOverrides) {
  Toys toys;
  SpreadCritic critic;
  toys.sampler.table = {{0.7, -0.4}, {-1.0, -1.0}};
  SearchParams p;
  p.n = 3, p.depth = 0, p.anchor = true;
  const SearchModels models{&toys.sampler, &toys.world, &critic, nullptr};
  const State root(torch::zeros({1, 2}, toy::options()));
  const auto anchor = torch::zeros({1, 2}, toy::options());
  auto g = make_generator(0);
  auto r = TreeSearch(p, models).search(root, g, anchor);
  EXPECT_TRUE(torch::equal(r.candidates[0][0], anchor[0]));
  EXPECT_NEAR(r.q[0][0].item<double>(), -0.65, 1e-12);
  EXPECT_NEAR(r.q[0][1].item<double>(), 0.0, 1e-12);
  EXPECT_NEAR(r.spread[0][2].item<double>(), 0.5, 1e-12);
  EXPECT_EQ(r.index.item<int64_t>(), 1);  // margin 0: plain argmax
  p.margin = 0.9;                         // threshold 0.636 < 0.65: still overrides
  EXPECT_EQ(TreeSearch(p, models).search(root, g, anchor).index.item<int64_t>(), 1);
  p.margin = 1.0;                         // threshold 0.707 > 0.65: keeps the policy's action
  r = TreeSearch(p, models).search(root, g, anchor);
  EXPECT_EQ(r.index.item<int64_t>(), 0);
  EXPECT_TRUE(torch::equal(r.action, anchor));
  // The reference search gates the same way, also beyond depth 0.
  for (int64_t depth : {0, 2}) {
    p.depth = depth, p.k = 2, p.n_leaf = 2;
    for (double margin : {0.0, 0.3, 1.0, 3.0}) {
      p.margin = margin;
      auto g1 = make_generator(5), g2 = make_generator(5);
      const auto batched = TreeSearch(p, models).search(State(toy::root_states(3)), g1, torch::zeros({3, 2}, toy::options()));
      const auto reference =
          ReferenceSearch(p, models).search(State(toy::root_states(3)), g2, torch::zeros({3, 2}, toy::options()));
      expect_same(batched, reference, "anchor D=" + std::to_string(depth) + " margin=" + std::to_string(margin));
    }
  }
  // A NaN anchor never blocks a valid pick, whatever the margin.
  critic.nan_at_origin = true;
  p.depth = 0, p.margin = 100.0;
  EXPECT_EQ(TreeSearch(p, models).search(root, g, anchor).index.item<int64_t>(), 1);
}

TEST(TreeSearch, AnchorMisuseIsAClearError) {
  Toys toys;
  SearchParams p;
  p.margin = 0.5;  // a margin is measured against the anchor
  EXPECT_THROW(TreeSearch(p, toys.models(false, false)), std::invalid_argument);
  p.margin = -1.0, p.anchor = true;
  EXPECT_THROW(TreeSearch(p, toys.models(false, false)), std::invalid_argument);
  p.margin = 0.0, p.depth = 0;
  const State root(toy::root_states(2));
  auto g = make_generator(0);
  EXPECT_THROW(TreeSearch(p, toys.models(false, false)).search(root, g), std::invalid_argument);
  EXPECT_THROW(TreeSearch(p, toys.models(false, false)).search(root, g, torch::zeros({3, 2}, toy::options())),
               std::invalid_argument);
  p.margin = 0.5;  // the goal critic reports no spread
  EXPECT_THROW(TreeSearch(p, toys.models(false, false)).search(root, g, torch::zeros({2, 2}, toy::options())),
               std::invalid_argument);
  p.anchor = false, p.margin = 0.0;
  EXPECT_THROW(TreeSearch(p, toys.models(false, false)).search(root, g, torch::zeros({2, 2}, toy::options())),
               std::invalid_argument);
}

}  // namespace
}  // namespace qwm::search
