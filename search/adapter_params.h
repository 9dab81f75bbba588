#pragma once
// The settings of the models/ adapters (search/adapters.h), as the config reads them: what EXPO's
// sampler proposes (expo.proposal) and how the ensemble critic reduces its members (search.critic,
// expo.act_critic).
#include <string>

namespace qwm::search {

// expo.proposal: what EXPO's sampler proposes at every node (docs/search.md).
enum class ExpoProposal {
  Edited,         // n base-policy samples, each edited (default)
  BaseAndEdited,  // ceil(n/2) base samples followed by the edits of the first floor(n/2)
  Otf,            // each candidate is the OTF argmax of its own otf_draws base + edited draws
};
ExpoProposal parse_expo_proposal(const std::string& text);  // "edited", "base_and_edited", "otf"
std::string to_string(ExpoProposal proposal);

// How the search reduces the ensemble's E values of Q(s, a) (config key search.critic).
struct CriticReduction {
  enum class Kind {
    Mean,     // mean over members (the paper's choice for acting)
    Min,      // min over all members
    Max,      // max over all members
    MinPair,  // min of a random pair of members (the TD target's reduction), fresh per call
    Lcb,      // mean - k * std over members: a lower confidence bound, pessimistic off-data
  };
  Kind kind = Kind::Mean;
  double k = 1.0;       // Lcb only
  bool target = false;  // reduce the Polyak-averaged target ensemble, not the online one

  static CriticReduction mean() { return {Kind::Mean, 1.0}; }
  static CriticReduction lcb(double k) { return {Kind::Lcb, k}; }
  bool operator==(const CriticReduction& other) const {
    return kind == other.kind && target == other.target && (kind != Kind::Lcb || k == other.k);
  }
};
// "mean", "min", "max", "min2", "lcb(1.5)", each optionally prefixed "target_" ("target_min2" is
// EXPO's acting rule, docs/search.md "Which critic ranks"); throws std::invalid_argument listing the forms.
CriticReduction parse_critic_reduction(const std::string& text);
std::string to_string(const CriticReduction& reduction);  // parse_critic_reduction inverts it


}  // namespace qwm::search
