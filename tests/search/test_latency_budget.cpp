// search.budget_ms: the ladder shrinks N, then D, and each decision takes the most expensive rung
// whose predicted time fits, on a clock whose answer is known by hand: a decision takes u ms per
// unit of cost, and with K 1, J 1 and N_leaf 2 a search of N at depth D >= 1 has
// N + (D - 1) N^2 + 2 N rows (N at depth 0), plus 8 for each of its 2 + 3 D network calls.
#include <gtest/gtest.h>

#include <stdexcept>
#include <utility>
#include <vector>

#include "search/latency_budget.h"
#include "toy_models.h"

namespace qwm::search {
namespace {

using Rung = std::pair<int64_t, int64_t>;  // (N, D)

SearchParams configured(int64_t n, int64_t depth) {
  SearchParams params;
  params.n = n;
  params.depth = depth;
  params.k = 1;
  params.beam = 1;
  params.n_leaf = 2;
  return params;
}

// One decision on a machine where a decision costs `ms_per_unit` per row: returns (N, D).
Rung decide(LatencyBudget& budget, int64_t batch, double ms_per_unit) {
  const auto params = budget.next(batch);
  budget.record(batch, ms_per_unit * LatencyBudget::cost(params));
  return {params.n, params.depth};
}

TEST(LatencyBudget, TheLadderShrinksNThenDepth) {
  LatencyBudget budget(configured(4, 2), 1.0);
  std::vector<Rung> rungs;
  for (const auto& p : budget.ladder()) rungs.emplace_back(p.n, p.depth);
  EXPECT_EQ(rungs, (std::vector<Rung>{{4, 2}, {3, 2}, {2, 2}, {4, 1}, {3, 1}, {2, 1}, {4, 0}, {3, 0}, {2, 0}}));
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

TEST(LatencyBudget, PicksTheLargestSearchThatFits) {
  // N 8, D 2 costs 152 = 15.2 ms; 9 ms fits N^2 + 3 N + 64 <= 90 at depth 2: N 3 (82).
  LatencyBudget budget(configured(8, 2), 9.0);
  EXPECT_EQ(decide(budget, 1, 0.1), Rung(8, 2));  // nothing measured yet
  for (int i = 0; i < 5; ++i) EXPECT_EQ(decide(budget, 1, 0.1), Rung(3, 2));
  // A budget below the cheapest rung gives the cheapest: best-of-2.
  LatencyBudget tight(configured(8, 2), 0.01);
  decide(tight, 1, 0.1);
  EXPECT_EQ(decide(tight, 1, 0.1), Rung(2, 0));
  // A budget the configured search fits keeps it.
  LatencyBudget loose(configured(8, 2), 100.0);
  decide(loose, 1, 0.1);
  EXPECT_EQ(decide(loose, 1, 0.1), Rung(8, 2));
}

TEST(LatencyBudget, FollowsTheLoadAndKeepsBatchSizesApart) {
  LatencyBudget budget(configured(8, 2), 9.0);
  decide(budget, 1, 0.1);
  EXPECT_EQ(decide(budget, 1, 0.1), Rung(3, 2));  // 82 x 0.1 = 8.2 ms
  // The machine gets twice as slow: no depth-2 or depth-1 search fits 9 ms any more (the
  // cheapest, N 2 D 1, costs 46 x 0.2), so depth 0 with the most candidates: N 8 (24 x 0.2).
  Rung last;
  for (int i = 0; i < 30; ++i) last = decide(budget, 1, 0.2);
  EXPECT_EQ(last, Rung(8, 0));
  // Batch 16 costs 1 ms per unit here and has its own mean: nothing fits, so the cheapest.
  decide(budget, 16, 1.0);
  EXPECT_EQ(decide(budget, 16, 1.0), Rung(2, 0));
  EXPECT_EQ(decide(budget, 1, 0.2), Rung(8, 0));
}

// BudgetedSearch: without a budget it is the configured TreeSearch; with one nothing can meet,
// the decisions after the first are best-of-2 by Q, and each is that rung's own search.
TEST(BudgetedSearch, IsTheConfiguredSearchOrTheBudgetsRung) {
  toy::TableSampler sampler;
  toy::LinearWorldModel world;
  toy::GoalCritic critic;
  const SearchModels models{&sampler, &world, &critic, nullptr};
  const State root(toy::root_states(3));
  const SearchParams params = configured(4, 2);
  auto g1 = toy::make_generator(7), g2 = toy::make_generator(7);
  BudgetedSearch unbudgeted(params, models);
  EXPECT_TRUE(torch::equal(unbudgeted.search(root, g1).scores, TreeSearch(params, models).search(root, g2).scores));
  EXPECT_EQ(Rung(unbudgeted.last_params().n, unbudgeted.last_params().depth), Rung(4, 2));

  BudgetedSearch budgeted(params, models, 1e-9);
  budgeted.search(root, g1);
  EXPECT_EQ(Rung(budgeted.last_params().n, budgeted.last_params().depth), Rung(4, 2));  // measured first
  auto best_of_two = params;
  best_of_two.n = 2;
  best_of_two.depth = 0;
  auto g3 = toy::make_generator(9), g4 = toy::make_generator(9);
  const auto chosen = budgeted.search(root, g3);
  EXPECT_EQ(Rung(budgeted.last_params().n, budgeted.last_params().depth), Rung(2, 0));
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
