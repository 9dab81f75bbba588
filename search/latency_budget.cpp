#include "search/latency_budget.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

namespace qwm::search {

namespace {
constexpr int64_t kSmallestN = 2;
constexpr double kMeanRate = 0.3;  // weight of the newest decision in the running mean
}  // namespace

LatencyBudget::LatencyBudget(const SearchParams& configured, double budget_ms) : budget_ms_(budget_ms) {
  if (!std::isfinite(budget_ms) || budget_ms <= 0)
    throw std::invalid_argument(fmt::format("search.budget_ms = {}: must be > 0 (0 turns the budget off)", budget_ms));
  const int64_t smallest_n = std::min(configured.n, kSmallestN);
  for (int64_t depth = configured.depth; depth >= 0; --depth) {
    for (int64_t n = configured.n; n >= smallest_n; --n) {
      SearchParams rung = configured;
      rung.n = n;
      rung.depth = depth;
      ladder_.push_back(rung);
    }
  }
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

const SearchParams& LatencyBudget::next(int64_t batch) {
  size_t chosen = 0;  // nothing measured yet at this batch size: the configured search
  const auto unit = ms_per_unit_.find(batch);
  if (unit != ms_per_unit_.end()) {
    chosen = ladder_.size() - 1;  // the cheapest, (2, 0), when none fits
    for (size_t r = 0; r < ladder_.size(); ++r) {
      if (unit->second * cost(ladder_[r]) <= budget_ms_) {
        chosen = r;
        break;
      }
    }
  }
  rung_[batch] = chosen;
  return ladder_[chosen];
}

void LatencyBudget::record(int64_t batch, double milliseconds) {
  const auto rung = rung_.find(batch);
  if (rung == rung_.end()) throw std::logic_error("LatencyBudget::record before next() at this batch size");
  if (!std::isfinite(milliseconds) || milliseconds < 0) return;
  const double unit = milliseconds / cost(ladder_[rung->second]);
  auto [mean, fresh] = ms_per_unit_.emplace(batch, unit);
  if (!fresh) mean->second += kMeanRate * (unit - mean->second);
}

BudgetedSearch::BudgetedSearch(const SearchParams& params, const SearchModels& models, double budget_ms)
    : models_(models), configured_(params, models) {
  if (budget_ms > 0) budget_.emplace(params, budget_ms);
}

SearchResult BudgetedSearch::search(const State& root, at::Generator& generator, const torch::Tensor& anchor) {
  if (!budget_) return configured_.search(root, generator, anchor);
  const int64_t batch = root.batch_size();
  const auto& params = budget_->next(batch);
  auto& rung = rungs_[{params.n, params.depth}];
  if (!rung) rung = std::make_unique<TreeSearch>(params, models_);
  last_params_ = &rung->params();
  const auto started = std::chrono::steady_clock::now();
  auto result = rung->search(root, generator, anchor);
  budget_->record(batch, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - started).count());
  return result;
}

}  // namespace qwm::search
