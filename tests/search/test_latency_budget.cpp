// search.budget_ms: the ladder shrinks N, then D, and each decision takes the most expensive rung
// whose predicted time fits, on a clock whose answer is known by hand (0.1 ms per unit of N (D + 1)).
#include <gtest/gtest.h>

#include <stdexcept>
#include <utility>
#include <vector>

#include "search/latency_budget.h"

namespace qwm::search {
namespace {

using Rung = std::pair<int64_t, int64_t>;  // (N, D)

SearchParams configured(int64_t n, int64_t depth) {
  SearchParams params;
  params.n = n;
  params.depth = depth;
  return params;
}

// One decision on a machine where a decision costs `ms_per_unit` per unit: returns (N, D).
Rung decide(LatencyBudget& budget, int64_t batch, double ms_per_unit) {
  const auto params = budget.next(batch);
  budget.record(batch, ms_per_unit * LatencyBudget::cost(params));
  return {params.n, params.depth};
}

TEST(LatencyBudget, TheLadderShrinksNThenDepth) {
  LatencyBudget budget(configured(5, 2), 1.0);
  std::vector<Rung> rungs;
  for (const auto& p : budget.ladder()) rungs.emplace_back(p.n, p.depth);
  EXPECT_EQ(rungs, (std::vector<Rung>{{5, 2}, {4, 2}, {3, 2}, {2, 2}, {2, 1}, {2, 0}}));
}

TEST(LatencyBudget, PicksTheLargestSearchThatFits) {
  // N 8, D 2 costs 24 units = 2.4 ms; 1 ms fits N (D + 1) <= 10, so N 3 at depth 2.
  LatencyBudget budget(configured(8, 2), 1.0);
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
  LatencyBudget budget(configured(8, 2), 1.25);
  decide(budget, 1, 0.1);
  EXPECT_EQ(decide(budget, 1, 0.1).first, 4);  // 4 x 3 x 0.1 = 1.2 ms
  // The machine gets twice as slow: the running mean follows and N falls to 2 (2 x 3 x 0.2).
  Rung last;
  for (int i = 0; i < 30; ++i) last = decide(budget, 1, 0.2);
  EXPECT_EQ(last, Rung(2, 2));
  // Batch 16 costs 10x per unit here and has its own mean: nothing fits 1.25 ms, so the cheapest.
  decide(budget, 16, 1.0);
  EXPECT_EQ(decide(budget, 16, 1.0), Rung(2, 0));
  EXPECT_EQ(decide(budget, 1, 0.2), Rung(2, 2));
}

TEST(LatencyBudget, BadInputIsAnError) {
  EXPECT_THROW(LatencyBudget(configured(8, 2), 0.0), std::invalid_argument);
  EXPECT_THROW(LatencyBudget(configured(8, 2), -1.0), std::invalid_argument);
  LatencyBudget budget(configured(8, 2), 1.0);
  EXPECT_THROW(budget.record(4, 1.0), std::logic_error);  // no next() at this batch size
}

}  // namespace
}  // namespace qwm::search
