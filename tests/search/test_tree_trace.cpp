// The tree of one decision (search/tree_trace.h; docs/search.md "The tree of one decision"), on a
// toy worked by hand: s' = s + a, Q(s, a) = -|s + a - g|^2 with g = (0.7, -0.4), and the same two
// candidates at every state, a^0 = (0.2, 0) and a^1 = (0.5, 0). With s = (x, 0) every Q is
// -((x + a_x - 0.7)^2 + 0.16). N 2, K 1, D 2, N_leaf 2, lambda 0.5, max / mean leaf, sum.
#include <gtest/gtest.h>

#include <vector>

#include "search/tree_planner.h"
#include "search/tree_trace.h"
#include "toy_models.h"

namespace qwm::search {
namespace {

struct HandToy {
  toy::TableSampler sampler;
  toy::LinearWorldModel world;
  toy::GoalCritic critic;
  HandToy() { sampler.table = {{0.2, 0.0}, {0.5, 0.0}}; }
  SearchModels models() { return {&sampler, &world, &critic, nullptr}; }
};

SearchParams hand_params(int64_t beam) {
  SearchParams p;
  p.n = 2, p.k = 1, p.depth = 2, p.beam = beam, p.n_leaf = 2, p.lambda = 0.5;
  return p;
}

DecisionTree traced_tree(HandToy& toy, int64_t beam, SearchResult* result = nullptr) {
  TreeTrace trace;
  auto generator = toy::make_generator(0);
  TreePlanner planner(hand_params(beam), toy.models());
  const auto r = planner.search(State(torch::zeros({1, 2}, toy::options())), generator, {}, &trace);
  if (result != nullptr) *result = r;
  return decision_tree(trace, 0);
}

std::vector<int64_t> parents_of(const DecisionTree& tree) {
  std::vector<int64_t> parents;
  for (const auto& node : tree.nodes) parents.push_back(node.parent);
  return parents;
}

TEST(TreeTrace, TheBeamsTreeByHand) {
  // Root action 0 leads to x = 0.2, whose candidates score Sigma = 0.5 Q = -0.125 and -0.08: J 1 keeps
  // a^1, to x = 0.7, whose leaf Q are -0.20 and -0.41 (mean -0.305): G = -0.08 + 0.25 (-0.305) =
  // -0.15625 and Q_ts = -0.41 + G = -0.56625. Root action 1 leads to x = 0.5, keeps a^0 (Sigma -0.08)
  // to the same leaf: Q_ts = -0.20 - 0.15625 = -0.35625, the chosen one.
  HandToy toy;
  SearchResult result;
  const auto tree = traced_tree(toy, /*beam=*/1, &result);
  ASSERT_EQ(tree.nodes.size(), 15u);
  EXPECT_EQ(parents_of(tree), (std::vector<int64_t>{-1, 0, 0, 1, 3, 3, 2, 6, 6, 5, 9, 9, 7, 12, 12}));
  const auto& n = tree.nodes;
  EXPECT_NEAR(*n[1].q, -0.41, 1e-12);
  EXPECT_NEAR(*n[1].backed_up, -0.56625, 1e-12);
  EXPECT_NEAR(*n[2].backed_up, -0.35625, 1e-12);
  EXPECT_NEAR(n[3].state[0], 0.2, 1e-12);
  EXPECT_EQ(n[3].depth, 1);
  EXPECT_EQ(n[3].k, 0);
  EXPECT_NEAR(*n[4].path_score, -0.125, 1e-12);
  EXPECT_NEAR(*n[5].path_score, -0.08, 1e-12);
  EXPECT_FALSE(*n[4].kept);
  EXPECT_TRUE(*n[5].kept);
  EXPECT_FALSE(n[4].backed_up.has_value());  // pruned: no path through it
  EXPECT_NEAR(*n[5].path_value, -0.15625, 1e-12);
  EXPECT_TRUE(*n[7].kept);
  EXPECT_FALSE(*n[8].kept);
  EXPECT_NEAR(n[9].state[0], 0.7, 1e-12);
  EXPECT_EQ(n[9].depth, 2);
  EXPECT_NEAR(*n[9].backed_up, -0.305, 1e-12);  // agg_leaf of the leaf Q
  EXPECT_NEAR(*n[10].q, -0.20, 1e-12);
  EXPECT_NEAR(*n[11].q, -0.41, 1e-12);
  EXPECT_FALSE(n[10].kept.has_value());  // a leaf action goes nowhere
  EXPECT_EQ(tree.chosen_root, 1);
  EXPECT_EQ(tree.chosen_path, (std::vector<int64_t>{0, 2, 6, 7, 12}));
  EXPECT_TRUE(n[7].chosen);
  EXPECT_FALSE(n[5].chosen);
  EXPECT_EQ(result.index[0].item<int64_t>(), 1);
}

TEST(TreeTrace, TheFullTreesValuesByHand) {
  // V(1 | x = 0.2) = max Q (-0.16) + max_n 0.5 V(2 | 0.2 + a^n), V(2 | 0.4) = mean(-0.17, -0.20) =
  // -0.185 and V(2 | 0.7) = -0.305: -0.16 - 0.0925 = -0.2525, Q_ts = -0.41 + 0.5 V(1) = -0.53625.
  // V(1 | 0.5) = -0.16 + max(0.5 (-0.305), 0.5 V(2 | 1.0) = 0.5 mean(-0.41, -0.80)) = -0.3125,
  // Q_ts = -0.20 - 0.15625 = -0.35625.
  HandToy toy;
  const auto tree = traced_tree(toy, /*beam=*/0);
  ASSERT_EQ(tree.nodes.size(), 21u);  // 1 + 2 + 2 states + 4 actions + 4 leaf states + 8 leaf actions
  const auto& n = tree.nodes;
  EXPECT_NEAR(*n[1].backed_up, -0.53625, 1e-12);
  EXPECT_NEAR(*n[2].backed_up, -0.35625, 1e-12);
  EXPECT_NEAR(*n[3].backed_up, -0.2525, 1e-12);  // the state x = 0.2: V(1)
  EXPECT_NEAR(*n[4].backed_up, 0.5 * -0.185, 1e-12);  // its a^0: lambda V(2 | 0.4)
  EXPECT_TRUE(*n[4].kept);
  EXPECT_FALSE(n[4].path_score.has_value());
  // The chosen path: a^1, x = 0.5, then a^0 (0.5 V(2 | 0.7) = -0.1525 beats -0.3025), x = 0.7.
  ASSERT_EQ(tree.chosen_path.size(), 5u);
  EXPECT_EQ(tree.chosen_path[1], 2);
  EXPECT_NEAR(n[tree.chosen_path[2]].state[0], 0.5, 1e-12);
  EXPECT_EQ(n[tree.chosen_path[3]].index, 0);
  EXPECT_NEAR(*n[tree.chosen_path[3]].backed_up, -0.1525, 1e-12);
  EXPECT_NEAR(n[tree.chosen_path[4]].state[0], 0.7, 1e-12);
  EXPECT_NEAR(*n[tree.chosen_path[4]].backed_up, -0.305, 1e-12);
}

TEST(TreeTrace, TracingChangesNothingTheSearchDecides) {
  // Random proposals, a stochastic model, K 3, D 3, J 2 and two roots: the traced decision equals
  // the untraced one, and the tree's root row says what the result says.
  toy::NoisySampler sampler;
  toy::LinearWorldModel world;
  world.use_generator = true;
  toy::WavyCritic critic;
  toy::ToyReward reward;
  SearchParams p;
  p.n = 3, p.k = 3, p.depth = 3, p.beam = 2, p.n_leaf = 2, p.lambda = 0.7;
  TreePlanner planner(p, {&sampler, &world, &critic, &reward});
  const State root(toy::root_states(2));
  auto plain_generator = toy::make_generator(7), traced_generator = toy::make_generator(7);
  const auto plain = planner.search(root, plain_generator);
  TreeTrace trace;
  const auto traced = planner.search(root, traced_generator, {}, &trace);
  EXPECT_TRUE(torch::equal(plain.action, traced.action));
  EXPECT_TRUE(torch::equal(plain.scores, traced.scores));
  EXPECT_TRUE(torch::equal(plain_generator.get_state(), traced_generator.get_state()));
  for (int64_t row = 0; row < 2; ++row) {
    const auto tree = decision_tree(trace, row);
    EXPECT_EQ(tree.chosen_root, plain.index[row].item<int64_t>());
    const auto& chosen = tree.nodes[tree.chosen_path[1]];
    EXPECT_NEAR(chosen.action[0], plain.action[row][0].item<double>(), 1e-12);
    EXPECT_NEAR(*chosen.backed_up, plain.scores[row][tree.chosen_root].item<double>(), 1e-12);
    // Per root action: 1 + 3 K N states and actions at depth 1, J K (1 + N) at depth 2, J K (1 + N_leaf) at 3.
    EXPECT_EQ(tree.nodes.size(), 1u + 3 * (1 + 3 * 4 + 2 * 3 * 4 + 2 * 3 * 3));
    EXPECT_EQ(tree.chosen_path.size(), 7u);  // the root, then an action and a state per depth
    EXPECT_EQ(tree.nodes[tree.chosen_path.back()].depth, 3);
    for (const auto& node : tree.nodes) {
      if (node.is_action && node.depth < 3) {
        EXPECT_TRUE(node.reward.has_value());
      }
    }
  }
  EXPECT_THROW(decision_tree(trace, 2), std::invalid_argument);
  EXPECT_THROW(decision_tree(TreeTrace(), 0), std::invalid_argument);
}

}  // namespace
}  // namespace qwm::search
