#pragma once
// A time budget per decision (search.budget_ms; docs/search.md, "A time budget per decision"): the
// search settings of each decision are chosen from a ladder that shrinks N first, then D,
//   (N, D), (N - 1, D), ..., (2, D), (N, D - 1), ..., (2, D - 1), ..., (N, 0), ..., (2, 0),
// as the first rung whose predicted time fits the budget (the last one when none does). The
// prediction is u * cost: cost() counts the (state, action) rows the sampler and the critic see in
// one decision plus a fixed price per network call, and u, the time per unit, is a running mean
// over the measured decisions of each batch size, so the choice follows the machine's load.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <utility>
#include <vector>

#include "search/params.h"
#include "search/planner.h"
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

 private:
  std::vector<SearchParams> ladder_;
  double budget_ms_;
  std::map<int64_t, double> ms_per_unit_;  // per batch size
  std::map<int64_t, size_t> rung_;         // the rung next() chose last, per batch size
};

// The tree planner (search.planner = tree): a TreeSearch of the configured settings, or, with
// budget_ms > 0, one of the LatencyBudget's rung for each decision, timed and recorded.
class BudgetedSearch : public Planner {
 public:
  BudgetedSearch(const SearchParams& params, const SearchModels& models, double budget_ms = 0);
  SearchResult search(const State& root, at::Generator& generator, const torch::Tensor& anchor = {});
  // search(root, generator, context.anchor): the tree keeps nothing across calls and has no
  // exploration noise of its own.
  SearchResult plan(const State& root, at::Generator& generator, const PlanContext& context) override {
    return search(root, generator, context.anchor);
  }
  const SearchParams& params() const { return configured_.params(); }  // the configured settings
  // The settings the last decision used (the configured ones before any).
  const SearchParams& last_params() const { return *last_params_; }

 private:
  SearchModels models_;
  TreeSearch configured_;
  const SearchParams* last_params_ = &configured_.params();
  std::optional<LatencyBudget> budget_;
  std::map<std::pair<int64_t, int64_t>, std::unique_ptr<TreeSearch>> rungs_;  // by (N, D)
};

}  // namespace qwm::search
