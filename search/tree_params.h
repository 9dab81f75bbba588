#pragma once
// Parameters of the world-model tree search (search/tree_search.h, search/tree_planner.h;
// docs/search.md "Parameters"). Plain fields so that the config system can bind them one to one
// (search.n, search.k, search.depth, search.beam, ...).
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
