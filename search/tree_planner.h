#pragma once
// The tree planner (search.planner = tree; docs/search.md, "Planners"): each decision is a
// TreeSearch (search/tree_search.h) of the configured settings or, with a time budget per decision
// (search.budget_ms; docs/search.md, "A time budget per decision"), of the settings the
// LatencyBudget picks. Those come from a ladder that keeps D longest, then K and N_leaf (halved
// together), and shrinks N first:
//   at each depth from D down to 1, for each width (K, N_leaf), (K/2, N_leaf/2), ..., (1, 1),
//   N from N down to 2; then depth 0 with N down to 2;
// as the first rung whose predicted time fits the budget (the last one when none does). A rung's
// predicted time is its own measured time (the mean of its 2nd to 4th uses) times the machine's load
// now; a rung not measured yet is predicted from the measured rung nearest to it in cost, scaled
// by cost(): the (state, action) rows the sampler and the critic see plus a price per network call.
// The load is 1 when the first rung is measured; after that, each decision on a rung measured
// past its first use moves it (a running mean) towards that rung's time now over its own time.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <tuple>
#include <vector>

#include "search/planner.h"
#include "search/tree_params.h"
#include "search/tree_search.h"

namespace qwm::search {

class LatencyBudget {
 public:
  // budget_ms > 0 (std::invalid_argument otherwise); `configured` is the top rung.
  LatencyBudget(const SearchParams& configured, double budget_ms);

  // The settings of the next decision over `batch` root states.
  const SearchParams& next(int64_t batch);
  // The wall time of a decision made with the settings next(batch) returned last.
  void record(int64_t batch, double milliseconds);

  const std::vector<SearchParams>& ladder() const { return ladder_; }
  double budget_ms() const { return budget_ms_; }
  // The cost of one decision per root state: the (state, action) rows, N at the root, then at
  // each depth d the paths alive times the actions each samples (N, or N_leaf at depth D), with
  // N K paths at depth 1, then N J K with a beam or N K times the paths above in the full tree;
  // plus kRowsPerCall for each of its 2 + 3 D network calls.
  static double cost(const SearchParams& params);
  // What a network call costs beside its rows, in rows: fitted to the paper search with Gaussian
  // proposals at B = 1 (N 2 D 0 took 0.58 ms, N 3 D 4 17.1 ms: 0.26 ms a call, 0.033 ms a row).
  static constexpr double kRowsPerCall = 8;
  // Uses of a rung whose times make its own: the first use (which also pays one-time costs such
  // as allocations) stands until the next kCalibrationUses replace it with their mean.
  static constexpr int kCalibrationUses = 3;

 private:
  struct RungTime {
    double ms_at_unit_load = 0;  // its time when the load is 1
    int uses = 0;
  };
  struct BatchTimes {
    std::vector<RungTime> rungs;  // by ladder index
    double load = 1;              // now against when the first rung was measured
    size_t chosen = 0;            // the rung next() returned last
  };
  double predicted_ms(const BatchTimes& times, size_t rung) const;

  std::vector<SearchParams> ladder_;
  std::vector<double> costs_;  // cost() of each rung
  double budget_ms_;
  std::map<int64_t, BatchTimes> batches_;  // per batch size: training and evaluation envs apart
};

// The tree planner: a TreeSearch of the configured settings, or, with budget_ms > 0, one of the
// LatencyBudget's rung for each decision, timed and recorded.
class TreePlanner : public Planner {
 public:
  TreePlanner(const SearchParams& params, const SearchModels& models, double budget_ms = 0);
  // `trace` (optional) receives the tree of the decision (search/tree_trace.h).
  SearchResult search(const State& root, at::Generator& generator, const torch::Tensor& anchor = {},
                      TreeTrace* trace = nullptr);
  // search(root, generator, context.anchor, context.tree_trace): the tree keeps nothing across calls
  // and has no exploration noise of its own.
  SearchResult plan(const State& root, at::Generator& generator, const PlanContext& context) override {
    return search(root, generator, context.anchor, context.tree_trace);
  }
  const SearchParams& params() const { return configured_.params(); }  // the configured settings
  // The settings the last decision used (the configured ones before any).
  const SearchParams& last_params() const { return *last_params_; }

 private:
  SearchModels models_;
  TreeSearch configured_;
  const SearchParams* last_params_ = &configured_.params();
  std::optional<LatencyBudget> budget_;
  std::map<std::tuple<int64_t, int64_t, int64_t, int64_t>, std::unique_ptr<TreeSearch>> rungs_;  // by (N, D, K, N_leaf)
};

}  // namespace qwm::search
