#include "search/adapter_params.h"

#include <fmt/format.h>

#include <stdexcept>
#include <string>

#include "search/option_text.h"

namespace qwm::search {

using option_text::normalised;
using option_text::split_call;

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

}  // namespace qwm::search
