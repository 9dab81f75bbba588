#pragma once
// Parameters of the world-model tree search (docs/search.md). Plain fields so that the config
// system can bind them one to one (search.n, search.k, search.depth, search.beam, ...).
#include <cstdint>
#include <string>

namespace qwm::search {

// A reduction over one tensor dimension. softmax(beta) is the softmax(beta * x)-weighted mean of
// x (beta = 0 is the mean, beta -> +inf the max, negative beta a soft min); logsumexp(beta) is
// (1 / beta) * log(sum_i exp(beta * x_i)), a smooth upper bound of the max (beta != 0).
struct Aggregation {
  enum class Kind { Max, Mean, Min, Softmax, LogSumExp };
  Kind kind = Kind::Max;
  double beta = 1.0;  // only used by Softmax and LogSumExp

  static Aggregation max() { return {Kind::Max, 1.0}; }
  static Aggregation mean() { return {Kind::Mean, 1.0}; }
  static Aggregation min() { return {Kind::Min, 1.0}; }
  static Aggregation softmax(double beta) { return {Kind::Softmax, beta}; }
  static Aggregation logsumexp(double beta) { return {Kind::LogSumExp, beta}; }
};

// How the node's own Q estimate V_Q and the look-ahead value V_r are mixed.
enum class Combine {
  Sum,       // V = V_Q + V_r (default; the appendix's lambda "removes the factor of 1/2")
  Mean,      // V = (V_Q + V_r) / 2 (the method section's equation)
  Weighted,  // V = alpha * V_Q + (1 - alpha) * V_r
};

// How the root action is chosen from the root scores Q_ts.
struct Selection {
  enum class Kind { Argmax, Softmax };
  Kind kind = Kind::Argmax;
  double temperature = 1.0;  // Softmax: P(n) proportional to exp(Q_ts(n) / temperature)

  static Selection argmax() { return {Kind::Argmax, 1.0}; }
  static Selection softmax(double temperature) { return {Kind::Softmax, temperature}; }
};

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

struct SearchParams {
  int64_t n = 8;       // N: candidate actions per state node (and at the root)
  int64_t k = 8;       // K: world-model samples per action
  int64_t depth = 4;   // D: world-model steps; 0 = best-of-N by Q
  int64_t beam = 1;    // J: surviving paths per root action; 0 = full tree (no pruning)
  int64_t n_leaf = 8;  // N_leaf: actions sampled at depth D
  double lambda = 0.1; // tree-search value discount (not the TD gamma)
  Aggregation agg_node = Aggregation::max();
  Aggregation agg_leaf = Aggregation::mean();
  Aggregation agg_branch = Aggregation::max();
  Combine combine = Combine::Sum;
  double alpha = 0.5;  // weight of V_Q when combine = weighted
  Selection select = Selection::argmax();
  // When the world model reports is_deterministic(), call it with k = 1 and broadcast the one
  // next state to the K copies (identical results, K times fewer world-model rows).
  bool collapse_deterministic = true;
  // The safe search (docs/search.md, "When the search hurts"). anchor: root candidate 0 is the
  // policy's own action, passed by the caller; the other N - 1 are sampled.
  bool anchor = false;
  // With anchor: the search's pick replaces candidate 0 only when its score beats candidate 0's
  // by more than margin * sqrt(sd_pick^2 + sd_0^2), sd the critic's spread (ensemble std) at the
  // root. 0 = plain argmax (a tie keeps the anchor).
  double margin = 0.0;

  // Throws std::invalid_argument naming the first bad field and its value.
  void validate() const;
};

// search.planner: which planner decides (docs/search.md, "Planners: the tree search and MPPI").
enum class PlannerKind { Tree, Mppi, Gumbel };
PlannerKind parse_planner_kind(const std::string& text);  // "tree", "mppi", "gumbel"
std::string to_string(PlannerKind kind);

// search.mppi: MPPI's settings (search/mppi.h), TD-MPC2's defaults.
struct MppiParams {
  int64_t horizon = 3;          // H: steps of each action sequence
  int64_t iterations = 6;       // refits of the sampling distribution
  int64_t samples = 512;        // sequences per iteration, the policy's included (0: match the tree search, see matched_samples)
  int64_t policy_samples = 24;  // of which rollouts of the policy
  int64_t elites = 64;          // the best sequences the distribution is refit to (at most samples)
  double temperature = 0.5;     // multiplies G - max G in the elite weights (TD-MPC2's convention)
  double min_std = 0.05;        // bounds of the per-step std
  double max_std = 2.0;
  double discount = 0.99;       // of the sequence value G
  bool warm_start = true;       // reuse the previous mean of a continuing episode
  // Not TD-MPC2's: every decision's sampling mean starts at policy sequence 0 (the warm start
  // aside), so that the Gaussian explores around the policy's own plan; needs policy_samples >= 1.
  bool centre_on_policy = false;

  // Throws std::invalid_argument naming the first bad field (samples must be resolved, > 0).
  void validate() const;
};

// search.gumbel: EfficientZero V2's sampled Gumbel search (search/gumbel_search.h), its defaults.
struct GumbelParams {
  int64_t root_samples = 16;   // m: sampled root actions (the arms of sequential halving)
  int64_t policy_samples = 4;  // of which kept as the policy drew them; the others are widened
  double widen = 3.0;          // the widened arms' spread about the draws' mean, in multiples of theirs
  int64_t inner_samples = 2;   // actions drawn at an inner node when it is first expanded
  int64_t simulations = 32;    // n: the budget per root
  double c_visit = 50;         // sigma(q) = (c_visit + max visits) c_scale q
  double c_scale = 0.1;
  double discount = 0.99;      // of the simulated returns
  bool noise = true;           // Gumbel noise at the root while collecting (EZ-V2 draws none for continuous actions)
  // Throws std::invalid_argument naming the first bad field.
  void validate() const;
};

// "max", "mean", "min", "softmax(2.5)", "logsumexp(4)" (case-insensitive, spaces ignored).
// Throws std::invalid_argument listing the valid forms.
Aggregation parse_aggregation(const std::string& text);
std::string to_string(const Aggregation& aggregation);  // parse_aggregation inverts it exactly

// "sum", "mean", "weighted".
Combine parse_combine(const std::string& text);
std::string to_string(Combine combine);

// "argmax", "softmax(0.5)" (the number is the temperature).
Selection parse_select(const std::string& text);
std::string to_string(const Selection& selection);

}  // namespace qwm::search
