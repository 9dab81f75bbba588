#include "search/tree_trace.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <limits>
#include <map>
#include <stdexcept>
#include <unordered_set>

#include "search/aggregate.h"

namespace qwm::search {
namespace {

// A tensor's values as float64 on the CPU, flat.
std::vector<double> flat_values(const torch::Tensor& t) {
  if (!t.defined()) return {};
  const auto c = t.to(torch::kCPU, torch::kFloat64).contiguous();
  return std::vector<double>(c.data_ptr<double>(), c.data_ptr<double>() + c.numel());
}

std::vector<int64_t> flat_indices(const torch::Tensor& t) {
  if (!t.defined()) return {};
  const auto c = t.to(torch::kCPU, torch::kLong).contiguous();
  return std::vector<int64_t>(c.data_ptr<int64_t>(), c.data_ptr<int64_t>() + c.numel());
}

std::vector<double> row_of(const std::vector<double>& flat, int64_t row, int64_t width) {
  return {flat.begin() + row * width, flat.begin() + (row + 1) * width};
}

double aggregate_list(const std::vector<double>& values, const Aggregation& aggregation) {
  return aggregate(torch::tensor(values, torch::kFloat64), 0, aggregation).item<double>();
}

// Builds the nodes of one root row from the trace, layer by layer (a parent before its children).
class TreeBuilder {
 public:
  TreeBuilder(const TreeTrace& trace, int64_t row) : trace_(trace), row_(row) { tree_.params = trace.params; }

  DecisionTree build() {
    auto parents = add_root();
    std::map<int64_t, int64_t> path_ends = parents;  // D = 1: the root actions end the paths
    for (size_t d = 0; d < trace_.layers.size(); ++d) {
      if (d + 1 == trace_.layers.size()) path_ends = parents;
      parents = add_layer(d, parents);
    }
    if (trace_.params.depth > 0 && trace_.params.beam > 0) back_up_beam(path_ends);
    if (trace_.params.depth > 0 && trace_.params.beam == 0) back_up_full_tree();
    choose_path();
    return std::move(tree_);
  }

 private:
  int64_t add(TreeNode node) {
    node.id = static_cast<int64_t>(tree_.nodes.size());
    if (node.parent >= 0) children_[node.parent].push_back(node.id);
    tree_.nodes.push_back(std::move(node));
    children_.emplace_back();
    return tree_.nodes.back().id;
  }

  // The root state and its N candidates; returns root candidate (b * N + n) -> its node.
  std::map<int64_t, int64_t> add_root() {
    const auto& result = trace_.result;
    const int64_t n = result.candidates.size(1), width = result.candidates.size(2);
    TreeNode root;
    root.state = row_of(flat_values(trace_.root_state), row_, trace_.root_state.size(1));
    add(root);
    const auto actions = flat_values(result.candidates[row_]), q = flat_values(result.q[row_]);
    const auto scores = flat_values(result.scores[row_]);
    const auto rewards = trace_.root_reward.defined() ? flat_values(trace_.root_reward[row_]) : std::vector<double>();
    std::map<int64_t, int64_t> ids;
    for (int64_t i = 0; i < n; ++i) {
      TreeNode node;
      node.parent = 0, node.is_action = true, node.index = i;
      node.action = row_of(actions, i, width);
      node.q = q[i], node.backed_up = scores[i];
      if (!rewards.empty()) node.reward = rewards[i];
      if (trace_.params.depth > 0) node.kept = true;
      ids[row_ * n + i] = add(node);
    }
    tree_.chosen_root = result.index[row_].item<int64_t>();
    return ids;
  }

  // The states of layer d whose parents are this row's, and their actions; returns the layer's
  // went_on entry -> its action node.
  std::map<int64_t, int64_t> add_layer(size_t d, const std::map<int64_t, int64_t>& parents) {
    const auto& layer = trace_.layers[d];
    const int64_t k = trace_.params.k, m = layer.states.size(0), n = layer.actions.size(1);
    const int64_t state_width = layer.states.size(1), action_width = layer.actions.size(2);
    const auto states = flat_values(layer.states), actions = flat_values(layer.actions), q = flat_values(layer.q);
    const auto rewards = flat_values(layer.reward), scores = flat_values(layer.score), values = flat_values(layer.value);
    const auto went_on = flat_indices(layer.went_on);
    const std::unordered_set<int64_t> going_on(went_on.begin(), went_on.end());
    const bool leaf = d + 1 == trace_.layers.size();
    std::map<int64_t, int64_t> action_nodes;  // flat candidate (state row * n + i) -> node
    for (int64_t s = 0; s < m; ++s) {
      const auto parent = parents.find(s / k);
      if (parent == parents.end()) continue;  // another root row's
      TreeNode state;
      state.parent = parent->second, state.depth = static_cast<int64_t>(d) + 1, state.k = s % k;
      state.state = row_of(states, s, state_width);
      if (!values.empty()) state.backed_up = values[s];
      const int64_t state_id = add(state);
      for (int64_t i = 0; i < n; ++i) {
        TreeNode node;
        node.parent = state_id, node.depth = state.depth, node.is_action = true, node.index = i;
        node.action = row_of(actions, s * n + i, action_width);
        node.q = q[s * n + i];
        if (!rewards.empty()) node.reward = rewards[s * n + i];
        if (!scores.empty()) node.path_score = scores[s * n + i];
        if (!leaf) node.kept = going_on.count(s * n + i) > 0;
        action_nodes[s * n + i] = add(node);
      }
    }
    std::map<int64_t, int64_t> next;
    for (size_t j = 0; j < went_on.size(); ++j) {
      const auto found = action_nodes.find(went_on[j]);
      if (found != action_nodes.end()) next[static_cast<int64_t>(j)] = found->second;
    }
    return next;
  }

  // The beam: every surviving path's G, handed up through its nodes and aggregated by agg_node.
  void back_up_beam(const std::map<int64_t, int64_t>& path_ends) {
    const auto g = flat_values(trace_.path_value);
    std::map<int64_t, std::vector<double>> through;  // node -> the G of the paths through it
    for (const auto& [entry, end] : path_ends) {
      tree_.nodes[end].path_value = g.at(entry);
      for (int64_t id = end; id > 0 && tree_.nodes[id].depth > 0; id = tree_.nodes[id].parent)
        through[id].push_back(g[entry]);
    }
    for (const auto& [id, values] : through) tree_.nodes[id].backed_up = aggregate_list(values, trace_.params.agg_node);
  }

  // The full tree: a state's V(d) comes with the trace; an action hands up agg_branch_k [r + lambda V(child k)].
  void back_up_full_tree() {
    for (auto& node : tree_.nodes) {
      if (!node.is_action || node.depth == 0 || children_[node.id].empty()) continue;
      std::vector<double> branches;
      for (int64_t child : children_[node.id])
        branches.push_back(node.reward.value_or(0.0) + trace_.params.lambda * tree_.nodes[child].backed_up.value());
      node.backed_up = aggregate_list(branches, trace_.params.agg_branch);
    }
  }

  void choose_path() {
    if (tree_.chosen_root < 0) return;
    int64_t at = 1 + tree_.chosen_root;
    tree_.chosen_path = {0, at};
    for (;;) {
      int64_t best = -1;
      double best_score = -std::numeric_limits<double>::infinity();
      for (int64_t child : children_[at]) {
        const auto& score = tree_.nodes[child].backed_up;
        if (score && *score > best_score) best = child, best_score = *score;  // NaN never wins
      }
      if (best < 0) break;
      tree_.chosen_path.push_back(at = best);
    }
    for (int64_t id : tree_.chosen_path) tree_.nodes[id].chosen = true;
  }

  const TreeTrace& trace_;
  const int64_t row_;
  DecisionTree tree_;
  std::vector<std::vector<int64_t>> children_;
};

}  // namespace

DecisionTree decision_tree(const TreeTrace& trace, int64_t row) {
  if (!trace.result.candidates.defined() || !trace.root_state.defined())
    throw std::invalid_argument("decision_tree: the trace holds no decision (was it passed to the search?)");
  const int64_t batch = trace.result.candidates.size(0);
  if (row < 0 || row >= batch)
    throw std::invalid_argument(fmt::format("decision_tree: row {} is out of range for {} root states", row, batch));
  return TreeBuilder(trace, row).build();
}

}  // namespace qwm::search
