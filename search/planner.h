#pragma once
// The decision-time planner (docs/search.md, "Planners: the tree search and MPPI"): the one
// interface the agents decide through, whichever planner `search.planner` names. Both planners use
// the same four ingredients (search/interfaces.h) and report their decision as a SearchResult.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "search/state.h"
#include "search/tree_search.h"

namespace qwm::search {

// What a decision may know beside the root states.
struct PlanContext {
  torch::Tensor anchor;           // [B, A]: the policy's own action (search.anchor), else undefined
  std::vector<int64_t> episodes;  // the episode of each root row; empty: nothing is kept across calls
  bool explore = false;           // collecting data: a planner with its own exploration noise adds it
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

// The (state, action) rows the sampler, the critic and the world model see in one decision, per
// root state, with no reward model: the unit in which the two planners' budgets are matched.
// `deterministic_world_model`: the tree search then calls the world model with k = 1 when
// collapse_deterministic is on.
int64_t network_rows(const SearchParams& params, bool deterministic_world_model);

}  // namespace qwm::search
