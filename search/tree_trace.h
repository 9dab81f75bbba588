#pragma once
// The tree one TreeSearch decision builds, for inspection (`qwm diagnose --tree`; docs/search.md
// "The tree of one decision"). TreeSearch::search fills a TreeTrace only when it is handed one;
// without it the kernel records nothing, and with it the kernel computes exactly the same numbers
// (the trace only keeps references to the tensors of each layer).
#include <torch/types.h>

#include <cstdint>
#include <optional>
#include <vector>

#include "search/planner.h"  // SearchResult
#include "search/tree_params.h"

namespace qwm::search {

// What the kernel computed for every root row, layer by layer, as it holds the tensors.
struct TreeTrace {
  // Depth d = 1..D: the states the world model predicted, flat, K consecutive rows per parent: the
  // parent of state row i is entry i / K of the previous layer's `went_on` (at d = 1: the root
  // candidate b * N + n).
  struct Layer {
    torch::Tensor states;   // [M_d, S]: member 0 of the predicted states
    torch::Tensor actions;  // [M_d, n_d, A]: N actions drawn at each (N_leaf at depth D)
    torch::Tensor q;        // [M_d, n_d]: Q(s_d, a_d)
    torch::Tensor reward;   // [M_d, n_d] at d < D when there is a reward model, else undefined
    torch::Tensor score;    // [M_d, n_d] beam, d < D: each candidate's path sum Sigma (else undefined)
    torch::Tensor went_on;  // [C_d] int64, d < D: the flat candidates (row * n_d + n) stepped on to depth
                            // d + 1, in the order of the next layer's parents (beam: the top J of each root)
    torch::Tensor value;    // [M_d]: the full tree's V(d); at depth D (both estimators) agg_leaf of its Q
  };

  SearchParams params;       // the decision's settings (with a time budget, the rung it ran)
  torch::Tensor root_state;  // [B, S]: member 0 of the roots
  torch::Tensor root_reward; // [B, N]: r(s_0, a_0) when there is a reward model and D >= 1
  std::vector<Layer> layers;
  torch::Tensor path_value;  // beam: [B N, P] G of each surviving path (the order of layer D-1's went_on)
  SearchResult result;       // what the search returned
};

// One node of the tree of one root row. A state node is the root or a state the world model
// predicted; an action node is an action drawn at its parent state (the root's are the candidates).
struct TreeNode {
  int64_t id = 0, parent = -1;  // parent -1: the root
  int64_t depth = 0;            // world-model steps from the root (an action has its state's depth)
  bool is_action = false;
  int64_t k = -1;               // a predicted state: which of the K world-model samples
  int64_t index = -1;           // an action: which of its state's candidates
  std::vector<double> state;    // a state node's state (member 0)
  std::vector<double> action;   // an action node's action
  std::optional<double> q;          // an action's Q(s, a)
  std::optional<double> reward;     // an action's r(s, a), with a reward model
  std::optional<double> path_score; // beam, an inner action: the path sum Sigma that ranked it
  std::optional<double> path_value; // beam, the last action of a surviving path: G = Sigma + lambda^D L
  // What the node hands up: a root action's Q_ts; a leaf state's agg_leaf Q; the full tree's V(d) of
  // a state and agg_branch_k [r + lambda V(child k)] of an action; in the beam, agg_node of the G of
  // the surviving paths through the node (none: every path through it was pruned).
  std::optional<double> backed_up;
  std::optional<bool> kept;     // an action at depth < D: stepped on (the beam: among its root's top J)
  bool chosen = false;          // on the chosen path
};

struct DecisionTree {
  SearchParams params;
  std::vector<TreeNode> nodes;  // by id: a node's parent comes before it
  int64_t chosen_root = -1;     // the index of the chosen root candidate
  // Node ids from the root: the chosen root action, then at each node the child with the highest
  // backed-up score (the first of ties), down to a leaf state.
  std::vector<int64_t> chosen_path;
};

// The tree of root row `row` of a traced decision (std::invalid_argument for a row out of range).
DecisionTree decision_tree(const TreeTrace& trace, int64_t row);

}  // namespace qwm::search
