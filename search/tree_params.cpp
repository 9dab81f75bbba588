#include "search/tree_params.h"

#include <fmt/format.h>

#include <cmath>
#include <stdexcept>

#include "search/option_text.h"

namespace qwm::search {
namespace {

using option_text::normalised;
using option_text::split_call;

constexpr const char* kAggregationForms =
    "max, mean, min, softmax(beta), logsumexp(beta) with a finite number beta (nonzero for "
    "logsumexp)";

void check_aggregation(const char* field, const Aggregation& agg) {
  if (!std::isfinite(agg.beta) ||
      (agg.kind == Aggregation::Kind::LogSumExp && agg.beta == 0.0)) {
    throw std::invalid_argument(fmt::format("search.{} = {}: beta must be finite{}", field,
                                            to_string(agg),
                                            agg.kind == Aggregation::Kind::LogSumExp
                                                ? " and nonzero for logsumexp"
                                                : ""));
  }
}

}  // namespace

Aggregation parse_aggregation(const std::string& text) {
  const std::string t = normalised(text);
  if (t == "max") return Aggregation::max();
  if (t == "mean") return Aggregation::mean();
  if (t == "min") return Aggregation::min();
  std::string name;
  double beta = 0.0;
  bool number_ok = false;
  if (split_call(t, name, beta, number_ok) && number_ok) {
    if (name == "softmax") return Aggregation::softmax(beta);
    if (name == "logsumexp" && beta != 0.0) return Aggregation::logsumexp(beta);
  }
  throw std::invalid_argument(fmt::format("unknown aggregation '{}': valid forms are {}", text,
                                          kAggregationForms));
}

std::string to_string(const Aggregation& aggregation) {
  switch (aggregation.kind) {
    case Aggregation::Kind::Max: return "max";
    case Aggregation::Kind::Mean: return "mean";
    case Aggregation::Kind::Min: return "min";
    case Aggregation::Kind::Softmax: return fmt::format("softmax({})", aggregation.beta);
    case Aggregation::Kind::LogSumExp: return fmt::format("logsumexp({})", aggregation.beta);
  }
  throw std::logic_error("to_string: invalid Aggregation kind");
}

Combine parse_combine(const std::string& text) {
  const std::string t = normalised(text);
  if (t == "sum") return Combine::Sum;
  if (t == "mean") return Combine::Mean;
  if (t == "weighted") return Combine::Weighted;
  throw std::invalid_argument(
      fmt::format("unknown combine '{}': valid names are sum, mean, weighted", text));
}

std::string to_string(Combine combine) {
  switch (combine) {
    case Combine::Sum: return "sum";
    case Combine::Mean: return "mean";
    case Combine::Weighted: return "weighted";
  }
  throw std::logic_error("to_string: invalid Combine");
}

Selection parse_select(const std::string& text) {
  const std::string t = normalised(text);
  if (t == "argmax") return Selection::argmax();
  std::string name;
  double temperature = 0.0;
  bool number_ok = false;
  if (split_call(t, name, temperature, number_ok) && number_ok && name == "softmax" &&
      temperature > 0.0) {
    return Selection::softmax(temperature);
  }
  throw std::invalid_argument(fmt::format(
      "unknown select '{}': valid forms are argmax, softmax(temperature) with temperature > 0",
      text));
}

std::string to_string(const Selection& selection) {
  switch (selection.kind) {
    case Selection::Kind::Argmax: return "argmax";
    case Selection::Kind::Softmax: return fmt::format("softmax({})", selection.temperature);
  }
  throw std::logic_error("to_string: invalid Selection kind");
}

void SearchParams::validate() const {
  auto fail = [](const std::string& message) { throw std::invalid_argument(message); };
  if (n < 1) fail(fmt::format("search.n = {}: need at least 1 candidate action per node", n));
  if (k < 1) fail(fmt::format("search.k = {}: need at least 1 world-model sample per action", k));
  if (depth < 0) fail(fmt::format("search.depth = {}: must be >= 0 (0 = best-of-N by Q)", depth));
  if (beam < 0) fail(fmt::format("search.beam = {}: must be >= 0 (0 = full tree)", beam));
  if (n_leaf < 1) fail(fmt::format("search.n_leaf = {}: need at least 1 leaf action", n_leaf));
  if (!std::isfinite(lambda) || lambda < 0.0) {
    fail(fmt::format("search.lambda = {}: must be a finite number >= 0", lambda));
  }
  if (!std::isfinite(alpha) || alpha < 0.0 || alpha > 1.0) {
    fail(fmt::format("search.alpha = {}: must be in [0, 1]", alpha));
  }
  if (!std::isfinite(margin) || margin < 0.0) {
    fail(fmt::format("search.margin = {}: must be a finite number >= 0", margin));
  }
  if (margin > 0.0 && !anchor) {
    fail(fmt::format("search.margin = {} needs search.anchor = true: the margin is measured "
                     "against the policy's own action",
                     margin));
  }
  check_aggregation("agg_node", agg_node);
  check_aggregation("agg_leaf", agg_leaf);
  check_aggregation("agg_branch", agg_branch);
  if (select.kind == Selection::Kind::Softmax &&
      !(std::isfinite(select.temperature) && select.temperature > 0.0)) {
    fail(fmt::format("search.select = {}: the temperature must be a finite number > 0",
                     to_string(select)));
  }
}

}  // namespace qwm::search
