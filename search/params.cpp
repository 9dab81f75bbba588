#include "search/params.h"

#include <fmt/format.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <stdexcept>

namespace qwm::search {
namespace {

std::string normalised(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (!std::isspace(static_cast<unsigned char>(c))) {
      out += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    }
  }
  return out;
}

// Splits "name(number)" into name and number; returns false when there is no parenthesis.
bool split_call(const std::string& text, std::string& name, double& value, bool& number_ok) {
  const auto open = text.find('(');
  if (open == std::string::npos) return false;
  name = text.substr(0, open);
  number_ok = false;
  if (text.back() != ')' || text.size() < open + 3) return true;
  const std::string inner = text.substr(open + 1, text.size() - open - 2);
  char* end = nullptr;
  value = std::strtod(inner.c_str(), &end);
  number_ok = end == inner.c_str() + inner.size() && std::isfinite(value);
  return true;
}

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

ExpoProposal parse_expo_proposal(const std::string& text) {
  const auto t = normalised(text);
  if (t == "edited") return ExpoProposal::Edited;
  if (t == "base_and_edited") return ExpoProposal::BaseAndEdited;
  if (t == "otf") return ExpoProposal::Otf;
  throw std::invalid_argument(fmt::format(
      "unknown expo.proposal '{}': valid names are edited, base_and_edited, otf", text));
}

std::string to_string(ExpoProposal proposal) {
  switch (proposal) {
    case ExpoProposal::Edited: return "edited";
    case ExpoProposal::BaseAndEdited: return "base_and_edited";
    case ExpoProposal::Otf: return "otf";
  }
  throw std::logic_error("to_string: invalid ExpoProposal");
}

CriticReduction parse_critic_reduction(const std::string& text) {
  auto t = normalised(text);
  const std::string target_prefix = "target_";
  const bool target = t.rfind(target_prefix, 0) == 0;
  if (target) t = t.substr(target_prefix.size());
  auto reduction = [target](CriticReduction r) {
    r.target = target;
    return r;
  };
  if (t == "mean") return reduction(CriticReduction::mean());
  if (t == "min") return reduction({CriticReduction::Kind::Min, 1.0});
  if (t == "max") return reduction({CriticReduction::Kind::Max, 1.0});
  if (t == "min2") return reduction({CriticReduction::Kind::MinPair, 1.0});
  std::string name;
  double k = 0.0;
  bool number_ok = false;
  if (split_call(t, name, k, number_ok) && number_ok && name == "lcb" && k >= 0.0)
    return reduction(CriticReduction::lcb(k));
  throw std::invalid_argument(fmt::format(
      "unknown critic reduction '{}': valid forms are mean, min, max, min2, lcb(k) with k >= 0, "
      "each of the online critics or, prefixed target_ (target_min2), of the target critics",
      text));
}

std::string to_string(const CriticReduction& reduction) {
  const std::string prefix = reduction.target ? "target_" : "";
  switch (reduction.kind) {
    case CriticReduction::Kind::Mean: return prefix + "mean";
    case CriticReduction::Kind::Min: return prefix + "min";
    case CriticReduction::Kind::Max: return prefix + "max";
    case CriticReduction::Kind::MinPair: return prefix + "min2";
    case CriticReduction::Kind::Lcb: return prefix + fmt::format("lcb({})", reduction.k);
  }
  throw std::logic_error("to_string: invalid CriticReduction");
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

PlannerKind parse_planner_kind(const std::string& text) {
  if (text == "tree") return PlannerKind::Tree;
  if (text == "mppi") return PlannerKind::Mppi;
  if (text == "gumbel") return PlannerKind::Gumbel;
  throw std::invalid_argument("planner '" + text + "': expected tree, mppi or gumbel");
}

std::string to_string(PlannerKind kind) {
  switch (kind) {
    case PlannerKind::Tree: return "tree";
    case PlannerKind::Mppi: return "mppi";
    case PlannerKind::Gumbel: return "gumbel";
  }
  return "tree";
}

void GumbelParams::validate() const {
  const auto fail = [](const std::string& what) { throw std::invalid_argument("search.gumbel." + what); };
  if (root_samples < 1) fail(fmt::format("root_samples = {}: must be >= 1", root_samples));
  if (policy_samples < 0 || policy_samples > root_samples)
    fail(fmt::format("policy_samples = {}: must be in [0, root_samples = {}]", policy_samples, root_samples));
  if (!std::isfinite(widen) || widen < 0) fail(fmt::format("widen = {}: must be finite and >= 0", widen));
  if (inner_samples < 1) fail(fmt::format("inner_samples = {}: must be >= 1", inner_samples));
  if (simulations < 1) fail(fmt::format("simulations = {}: must be >= 1", simulations));
  if (!std::isfinite(c_visit) || c_visit < 0) fail(fmt::format("c_visit = {}: must be finite and >= 0", c_visit));
  if (!std::isfinite(c_scale) || c_scale < 0) fail(fmt::format("c_scale = {}: must be finite and >= 0", c_scale));
  if (!std::isfinite(discount) || discount < 0 || discount > 1) fail(fmt::format("discount = {}: must be in [0, 1]", discount));
}

void MppiParams::validate() const {
  const auto fail = [](const std::string& what) { throw std::invalid_argument("search.mppi." + what); };
  if (horizon < 1) fail(fmt::format("horizon = {}: must be >= 1", horizon));
  if (iterations < 1) fail(fmt::format("iterations = {}: must be >= 1", iterations));
  if (samples < 1) fail(fmt::format("samples = {}: must be >= 1 once resolved", samples));
  if (policy_samples < 0 || policy_samples >= samples)
    fail(fmt::format("policy_samples = {}: must be in [0, samples = {}) so that some sequences are sampled",
                     policy_samples, samples));
  if (elites < 1) fail(fmt::format("elites = {}: must be >= 1", elites));
  if (centre_on_policy && policy_samples < 1) fail("centre_on_policy needs policy_samples >= 1");
  if (!std::isfinite(temperature) || temperature <= 0) fail(fmt::format("temperature = {}: must be > 0", temperature));
  if (!std::isfinite(min_std) || min_std < 0) fail(fmt::format("min_std = {}: must be >= 0", min_std));
  if (!std::isfinite(max_std) || max_std < min_std)
    fail(fmt::format("max_std = {}: must be finite and >= min_std = {}", max_std, min_std));
  if (!std::isfinite(discount) || discount < 0 || discount > 1) fail(fmt::format("discount = {}: must be in [0, 1]", discount));
}

}  // namespace qwm::search
