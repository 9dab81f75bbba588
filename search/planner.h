#pragma once
// The decision-time planner (docs/search.md, "Planners"): the one interface the agents decide
// through, whichever planner `search.planner` names (the tree, search/tree_planner.h; MPPI,
// search/mppi.h; the Gumbel search, search/gumbel_search.h). Every planner runs over the same four
// ingredients (search/interfaces.h) and reports its decision as a SearchResult.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "search/interfaces.h"
#include "search/state.h"

namespace qwm::search {

// search.planner: which planner decides.
enum class PlannerKind { Tree, Mppi, Gumbel };
PlannerKind parse_planner_kind(const std::string& text);  // "tree", "mppi", "gumbel"
std::string to_string(PlannerKind kind);

// One decision for each of B root states. A planner fills what it has: candidates are the root
// actions it chose among, scores what it ranked them by.
struct SearchResult {
  torch::Tensor action;      // [B, A]: the chosen root candidate of every environment
  torch::Tensor index;       // [B] int64: its position among the root candidates
  torch::Tensor candidates;  // [B, N, A]: the root candidates a_0^n
  torch::Tensor scores;      // [B, N]: the search scores Q_ts(s_0, a_0^n)
  torch::Tensor q;           // [B, N]: the plain Q(s_0, a_0^n) (diagnostics)
  torch::Tensor spread;      // [B, N]: the critic's spread at the root (undefined if it has none)
  torch::Tensor all_nan;     // [B] bool: every score NaN, so index 0 was taken (see docs)
  torch::Tensor visits;      // [B, N] int64: simulations of each candidate (the gumbel planner; else undefined)
};

// The ingredients of one search. Non-owning; `reward` may be null (r = 0).
struct SearchModels {
  ActionSampler* sampler = nullptr;
  WorldModel* world_model = nullptr;
  Critic* critic = nullptr;
  RewardModel* reward = nullptr;

  void check() const;  // throws std::invalid_argument when a required model is missing
};

struct TreeTrace;  // search/tree_trace.h

// What a decision may know beside the root states.
struct PlanContext {
  torch::Tensor anchor;           // [B, A]: the policy's own action (search.anchor), else undefined
  std::vector<int64_t> episodes;  // the episode of each root row; empty: nothing is kept across calls
  bool explore = false;           // collecting data: a planner with its own exploration noise adds it
  TreeTrace* tree_trace = nullptr;  // the tree planner records its tree here (`qwm diagnose --tree`); others ignore it
};

class Planner {
 public:
  virtual ~Planner() = default;
  // One decision for each of the B root states (every member [B, ...]), under
  // c10::InferenceMode; all randomness from `generator`.
  virtual SearchResult plan(const State& root, at::Generator& generator, const PlanContext& context) = 0;
  // Forgets whatever was kept across calls (an evaluation starts or ends).
  virtual void reset() {}
};

}  // namespace qwm::search
