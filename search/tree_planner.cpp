#include "search/tree_planner.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace qwm::search {

namespace {
constexpr int64_t kSmallestN = 2;
constexpr double kLoadRate = 0.3;  // weight of the newest decision in the running mean of the load
}  // namespace

LatencyBudget::LatencyBudget(const SearchParams& configured, double budget_ms) : budget_ms_(budget_ms) {
  if (!std::isfinite(budget_ms) || budget_ms <= 0)
    throw std::invalid_argument(fmt::format("search.budget_ms = {}: must be > 0 (0 turns the budget off)", budget_ms));
  const int64_t smallest_n = std::min(configured.n, kSmallestN);
  const auto add_rungs = [&](int64_t depth, int64_t k, int64_t n_leaf) {
    for (int64_t n = configured.n; n >= smallest_n; --n) {
      SearchParams rung = configured;
      rung.n = n;
      rung.depth = depth;
      rung.k = k;
      rung.n_leaf = n_leaf;
      ladder_.push_back(rung);
    }
  };
  for (int64_t depth = configured.depth; depth >= 1; --depth) {
    for (int64_t k = configured.k, n_leaf = configured.n_leaf;; k = (k + 1) / 2, n_leaf = (n_leaf + 1) / 2) {
      add_rungs(depth, k, n_leaf);
      if (k == 1 && n_leaf == 1) break;
    }
  }
  add_rungs(0, configured.k, configured.n_leaf);  // depth 0 samples no next states: K and N_leaf unused
  for (const auto& rung : ladder_) costs_.push_back(cost(rung));
}

double LatencyBudget::cost(const SearchParams& params) {
  const double n = static_cast<double>(params.n), k = static_cast<double>(params.k);
  double rows = n, paths = n * k;
  for (int64_t d = 1; d <= params.depth; ++d) {
    rows += paths * (d == params.depth ? static_cast<double>(params.n_leaf) : n);
    paths = params.beam > 0 ? n * static_cast<double>(params.beam) * k : paths * n * k;
  }
  return rows + kRowsPerCall * static_cast<double>(2 + 3 * params.depth);
}

double LatencyBudget::predicted_ms(const BatchTimes& times, size_t rung) const {
  // The reference: the rung itself once measured past its first use, else the rung nearest in cost
  // that is, else (nothing measured twice yet) the same among the rungs used once. A first use
  // pays one-time costs, so a rung seen once is not judged by that time alone.
  const auto reference = [&](int uses) {
    if (times.rungs[rung].uses >= uses) return rung;
    size_t nearest = times.rungs.size();
    double distance = std::numeric_limits<double>::infinity();
    for (size_t r = 0; r < times.rungs.size(); ++r) {
      if (times.rungs[r].uses < uses) continue;
      const double d = std::max(costs_[r] / costs_[rung], costs_[rung] / costs_[r]);  // orders rungs as |log ratio| does
      if (d < distance) {
        nearest = r;
        distance = d;
      }
    }
    return nearest;
  };
  size_t from = reference(2);
  if (from == times.rungs.size()) from = reference(1);
  return times.load * times.rungs[from].ms_at_unit_load * costs_[rung] / costs_[from];
}

const SearchParams& LatencyBudget::next(int64_t batch) {
  auto& times = batches_[batch];
  if (times.rungs.empty()) times.rungs.resize(ladder_.size());
  const bool measured = std::any_of(times.rungs.begin(), times.rungs.end(), [](const RungTime& r) { return r.uses > 0; });
  times.chosen = 0;  // nothing measured yet at this batch size: the configured search
  if (measured) {
    times.chosen = ladder_.size() - 1;  // the cheapest, (2, 0), when none fits
    for (size_t r = 0; r < ladder_.size(); ++r) {
      if (predicted_ms(times, r) <= budget_ms_) {
        times.chosen = r;
        break;
      }
    }
  }
  return ladder_[times.chosen];
}

void LatencyBudget::record(int64_t batch, double milliseconds) {
  const auto found = batches_.find(batch);
  if (found == batches_.end()) throw std::logic_error("LatencyBudget::record before next() at this batch size");
  if (!std::isfinite(milliseconds) || milliseconds < 0) return;
  BatchTimes& times = found->second;
  RungTime& rung = times.rungs[times.chosen];
  // A rung's own work is fixed, so what its time does beside its own measure is the load. Its
  // first use pays one-time costs, so the load is read only once a later use has measured it.
  if (rung.uses >= 2 && rung.ms_at_unit_load > 0)
    times.load += kLoadRate * (milliseconds / rung.ms_at_unit_load - times.load);
  const double at_unit_load = milliseconds / times.load;
  if (rung.uses <= 1) {
    rung.ms_at_unit_load = at_unit_load;  // the first use stands in until the second replaces it
  } else if (rung.uses <= kCalibrationUses) {
    rung.ms_at_unit_load += (at_unit_load - rung.ms_at_unit_load) / rung.uses;  // the mean of uses 2 ..
  }
  ++rung.uses;
}

TreePlanner::TreePlanner(const SearchParams& params, const SearchModels& models, double budget_ms)
    : models_(models), configured_(params, models) {
  if (budget_ms > 0) budget_.emplace(params, budget_ms);
}

SearchResult TreePlanner::search(const State& root, at::Generator& generator, const torch::Tensor& anchor,
                                TreeTrace* trace) {
  if (!budget_) return configured_.search(root, generator, anchor, trace);
  const int64_t batch = root.batch_size();
  const auto& params = budget_->next(batch);
  auto& rung = rungs_[{params.n, params.depth, params.k, params.n_leaf}];
  if (!rung) rung = std::make_unique<TreeSearch>(params, models_);
  last_params_ = &rung->params();
  const auto started = std::chrono::steady_clock::now();
  auto result = rung->search(root, generator, anchor, trace);
  budget_->record(batch, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - started).count());
  return result;
}

}  // namespace qwm::search
