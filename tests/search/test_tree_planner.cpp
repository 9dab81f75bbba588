// The tree planner and its time budget (search/tree_planner.h). search.budget_ms: the ladder
// keeps D, then K and N_leaf, and shrinks N first; each decision takes the first rung whose
// predicted time fits, on a clock whose answer is known by hand: a decision takes u ms per unit of
// cost (unless a test slows one rung down), and with K 1, J 1 and N_leaf 2 a search of N at depth
// 2 costs N + N^2 + 2 N rows plus 8 for each of its 8 network calls, at depth 1 N + 2 N rows
// (N + N with N_leaf 1) plus 8 x 5.
#include <gtest/gtest.h>

#include <stdexcept>
#include <tuple>
#include <vector>

#include "search/tree_planner.h"
#include "toy_models.h"

namespace qwm::search {
namespace {

using Rung = std::tuple<int64_t, int64_t, int64_t, int64_t>;  // (N, D, K, N_leaf)

Rung rung_of(const SearchParams& p) { return {p.n, p.depth, p.k, p.n_leaf}; }

SearchParams configured(int64_t n, int64_t depth, int64_t k = 1, int64_t n_leaf = 2) {
  SearchParams params;
  params.n = n;
  params.depth = depth;
  params.k = k;
  params.beam = 1;
  params.n_leaf = n_leaf;
  return params;
}

// One decision on a machine where a decision costs `ms_per_unit` per unit of cost, and the rung
// `slow` `slowdown` times that: returns the rung decided on.
Rung decide(LatencyBudget& budget, int64_t batch, double ms_per_unit, Rung slow = {}, double slowdown = 1) {
  const auto params = budget.next(batch);
  const double factor = rung_of(params) == slow ? slowdown : 1.0;
  budget.record(batch, factor * ms_per_unit * LatencyBudget::cost(params));
  return rung_of(params);
}

TEST(LatencyBudget, TheLadderKeepsDepthThenWidthAndShrinksNFirst) {
  LatencyBudget budget(configured(3, 2, 2, 2), 1.0);
  std::vector<Rung> rungs;
  for (const auto& p : budget.ladder()) rungs.push_back(rung_of(p));
  EXPECT_EQ(rungs, (std::vector<Rung>{{3, 2, 2, 2}, {2, 2, 2, 2}, {3, 2, 1, 1}, {2, 2, 1, 1},
                                      {3, 1, 2, 2}, {2, 1, 2, 2}, {3, 1, 1, 1}, {2, 1, 1, 1},
                                      {3, 0, 2, 2}, {2, 0, 2, 2}}));
  // K and N_leaf halve together, rounding up, down to 1 each.
  LatencyBudget paper(configured(2, 1, 8, 3), 1.0);
  std::vector<std::pair<int64_t, int64_t>> widths;
  for (const auto& p : paper.ladder())
    if (p.depth == 1 && p.n == 2) widths.emplace_back(p.k, p.n_leaf);
  EXPECT_EQ(widths, (std::vector<std::pair<int64_t, int64_t>>{{8, 3}, {4, 2}, {2, 1}, {1, 1}}));
}

TEST(LatencyBudget, CostCountsTheRowsAndCallsOfEveryDepth) {
  EXPECT_EQ(LatencyBudget::cost(configured(8, 2)), 8 + 64 + 16 + 8 * 8);
  EXPECT_EQ(LatencyBudget::cost(configured(2, 1)), 2 + 4 + 8 * 5);
  EXPECT_EQ(LatencyBudget::cost(configured(2, 0)), 2 + 8 * 2);
  // The paper's search (K 8, J 1, N_leaf 8): 8 + 3 x (8 x 8 paths x 8 actions) + 64 x 8 leaves.
  EXPECT_EQ(LatencyBudget::cost(SearchParams{}), 8 + 3 * 512 + 512 + 8 * 14);
  auto full = configured(3, 2);
  full.beam = 0;  // the full tree: 3 paths at depth 1, 3 x 3 at depth 2
  EXPECT_EQ(LatencyBudget::cost(full), 3 + 3 * 3 + 9 * 2 + 8 * 8);
}

TEST(LatencyBudget, PicksTheFirstRungThatFits) {
  // N 8, D 2 costs 152 = 15.2 ms; 9 ms fits N^2 + 3 N + 64 <= 90 at depth 2: N 3 (82).
  LatencyBudget budget(configured(8, 2), 9.0);
  EXPECT_EQ(decide(budget, 1, 0.1), Rung(8, 2, 1, 2));  // nothing measured yet
  for (int i = 0; i < 5; ++i) EXPECT_EQ(decide(budget, 1, 0.1), Rung(3, 2, 1, 2));
  // A budget below the cheapest rung gives the cheapest: best-of-2.
  LatencyBudget tight(configured(8, 2), 0.01);
  decide(tight, 1, 0.1);
  EXPECT_EQ(decide(tight, 1, 0.1), Rung(2, 0, 1, 2));
  // A budget the configured search fits keeps it.
  LatencyBudget loose(configured(8, 2), 100.0);
  decide(loose, 1, 0.1);
  EXPECT_EQ(decide(loose, 1, 0.1), Rung(8, 2, 1, 2));
}

TEST(LatencyBudget, ARungsOwnTimeOverridesTheCostModel) {
  // N 3 at depth 2 takes 1.5 x what its cost says: 12.3 ms, over the 9 ms. Once measured twice it
  // is passed over for the next rung down that fits by its own time, N 2 at depth 2 (7.4 ms).
  LatencyBudget budget(configured(8, 2), 9.0);
  const Rung slow(3, 2, 1, 2);
  Rung last;
  for (int i = 0; i < 20; ++i) last = decide(budget, 1, 0.1, slow, 1.5);
  EXPECT_EQ(last, Rung(2, 2, 1, 2));
  for (int i = 0; i < 5; ++i) EXPECT_EQ(decide(budget, 1, 0.1, slow, 1.5), Rung(2, 2, 1, 2));
}

TEST(LatencyBudget, FollowsTheLoadAndKeepsBatchSizesApart) {
  LatencyBudget budget(configured(8, 2), 9.0);
  for (int i = 0; i < 5; ++i) decide(budget, 1, 0.1);
  EXPECT_EQ(decide(budget, 1, 0.1), Rung(3, 2, 1, 2));  // 82 x 0.1 = 8.2 ms
  // The machine gets twice as slow: no depth-2 search fits 9 ms any more (the cheapest, N 2 with
  // N_leaf 1, costs 72 x 0.2), nor one at depth 1 with N_leaf 2 (N 2: 46 x 0.2); N 2 at depth 1
  // with N_leaf 1 does (44 x 0.2 = 8.8 ms).
  Rung last;
  for (int i = 0; i < 30; ++i) last = decide(budget, 1, 0.2);
  EXPECT_EQ(last, Rung(2, 1, 1, 1));
  // Batch 16 costs 1 ms per unit here and has its own times: nothing fits, so the cheapest.
  decide(budget, 16, 1.0);
  EXPECT_EQ(decide(budget, 16, 1.0), Rung(2, 0, 1, 2));
  EXPECT_EQ(decide(budget, 1, 0.2), Rung(2, 1, 1, 1));
}

// TreePlanner: without a budget it is the configured TreeSearch; with one nothing can meet,
// the decisions after the first are best-of-2 by Q, and each is that rung's own search.
TEST(TreePlanner, IsTheConfiguredSearchOrTheBudgetsRung) {
  toy::TableSampler sampler;
  toy::LinearWorldModel world;
  toy::GoalCritic critic;
  const SearchModels models{&sampler, &world, &critic, nullptr};
  const State root(toy::root_states(3));
  const SearchParams params = configured(4, 2);
  auto g1 = toy::make_generator(7), g2 = toy::make_generator(7);
  TreePlanner unbudgeted(params, models);
  EXPECT_TRUE(torch::equal(unbudgeted.search(root, g1).scores, TreeSearch(params, models).search(root, g2).scores));
  EXPECT_EQ(rung_of(unbudgeted.last_params()), Rung(4, 2, 1, 2));

  TreePlanner budgeted(params, models, 1e-9);
  budgeted.search(root, g1);
  EXPECT_EQ(rung_of(budgeted.last_params()), Rung(4, 2, 1, 2));  // measured first
  auto best_of_two = params;
  best_of_two.n = 2;
  best_of_two.depth = 0;
  auto g3 = toy::make_generator(9), g4 = toy::make_generator(9);
  const auto chosen = budgeted.search(root, g3);
  EXPECT_EQ(rung_of(budgeted.last_params()), Rung(2, 0, 1, 2));
  EXPECT_TRUE(torch::equal(chosen.scores, TreeSearch(best_of_two, models).search(root, g4).scores));
}

TEST(LatencyBudget, BadInputIsAnError) {
  EXPECT_THROW(LatencyBudget(configured(8, 2), 0.0), std::invalid_argument);
  EXPECT_THROW(LatencyBudget(configured(8, 2), -1.0), std::invalid_argument);
  LatencyBudget budget(configured(8, 2), 1.0);
  EXPECT_THROW(budget.record(4, 1.0), std::logic_error);  // no next() at this batch size
}

}  // namespace
}  // namespace qwm::search
