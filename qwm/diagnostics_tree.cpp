#include "qwm/diagnostics_tree.h"

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <limits>
#include <optional>
#include <stdexcept>

#include "models/atomic_file.h"
#include "qwm/qwm_policy.h"
#include "qwm/trainer.h"  // load_run_agent

namespace fs = std::filesystem;

namespace qwm {
namespace {

std::vector<double> row_values(const torch::Tensor& row) {
  const auto c = row.to(torch::kCPU, torch::kFloat64).contiguous();
  return std::vector<double>(c.data_ptr<double>(), c.data_ptr<double>() + c.numel());
}

nlohmann::json optional_json(const std::optional<double>& value) {
  return value ? nlohmann::json(*value) : nlohmann::json(nullptr);
}

nlohmann::json params_json(const search::SearchParams& p) {
  return {{"n", p.n}, {"k", p.k}, {"depth", p.depth}, {"beam", p.beam}, {"n_leaf", p.n_leaf},
          {"lambda", p.lambda}, {"agg_node", search::to_string(p.agg_node)},
          {"agg_leaf", search::to_string(p.agg_leaf)}, {"agg_branch", search::to_string(p.agg_branch)},
          {"combine", search::to_string(p.combine)}, {"alpha", p.alpha}, {"select", search::to_string(p.select)},
          {"anchor", p.anchor}, {"margin", p.margin}};
}

nlohmann::json node_json(const search::TreeNode& node) {
  return {{"id", node.id},
          {"parent", node.parent < 0 ? nlohmann::json(nullptr) : nlohmann::json(node.parent)},
          {"depth", node.depth},
          {"kind", node.is_action ? "action" : "state"},
          {"k", node.k < 0 ? nlohmann::json(nullptr) : nlohmann::json(node.k)},
          {"index", node.index < 0 ? nlohmann::json(nullptr) : nlohmann::json(node.index)},
          {"state", node.is_action ? nlohmann::json(nullptr) : nlohmann::json(node.state)},
          {"action", node.is_action ? nlohmann::json(node.action) : nlohmann::json(nullptr)},
          {"q", optional_json(node.q)},
          {"reward", optional_json(node.reward)},
          {"path_score", optional_json(node.path_score)},
          {"path_value", optional_json(node.path_value)},
          {"backed_up", optional_json(node.backed_up)},
          {"kept", node.kept ? nlohmann::json(*node.kept) : nlohmann::json(nullptr)},
          {"chosen", node.chosen}};
}

// What colours a node in the picture: its backed-up score, else its Q (a leaf action).
std::optional<double> colour_score(const search::TreeNode& node) {
  if (node.backed_up && std::isfinite(*node.backed_up)) return node.backed_up;
  if (node.q && std::isfinite(*node.q)) return node.q;
  return std::nullopt;
}

// Node positions: a column per depth for states and one for actions, rows in depth-first order of
// the leaves, a parent level with the middle of its children.
struct TreeLayout {
  std::vector<int> column;
  std::vector<double> row;
  int columns = 0;
  int leaves = 0;
};

TreeLayout lay_out(const std::vector<search::TreeNode>& nodes) {
  TreeLayout layout;
  layout.column.resize(nodes.size());
  layout.row.assign(nodes.size(), 0.0);
  std::vector<std::vector<int64_t>> children(nodes.size());
  for (const auto& node : nodes) {
    if (node.parent >= 0) children[node.parent].push_back(node.id);
    layout.column[node.id] = static_cast<int>(2 * node.depth + (node.is_action ? 1 : 0));
    layout.columns = std::max(layout.columns, layout.column[node.id] + 1);
  }
  std::vector<int64_t> order, stack{0};
  while (!stack.empty()) {  // depth-first, children in order
    const int64_t id = stack.back();
    stack.pop_back();
    order.push_back(id);
    for (auto child = children[id].rbegin(); child != children[id].rend(); ++child) stack.push_back(*child);
  }
  for (int64_t id : order)
    if (children[id].empty()) layout.row[id] = layout.leaves++;
  // A child's id is above its parent's, so one pass from the last node down places every parent.
  for (auto id = static_cast<int64_t>(nodes.size()) - 1; id >= 0; --id)
    if (!children[id].empty()) layout.row[id] = (layout.row[children[id].front()] + layout.row[children[id].back()]) / 2;
  return layout;
}

cv::Scalar colour_of(double score, double low, double high) {
  const double t = high > low ? (score - low) / (high - low) : 0.5;
  cv::Mat level(1, 1, CV_8UC1, cv::Scalar(std::clamp(t, 0.0, 1.0) * 255));
  cv::Mat colour;
  cv::applyColorMap(level, colour, cv::COLORMAP_VIRIDIS);
  const auto bgr = colour.at<cv::Vec3b>(0, 0);
  return {static_cast<double>(bgr[0]), static_cast<double>(bgr[1]), static_cast<double>(bgr[2])};
}

// The picture's geometry: pixels of a row and a column, and where the tree starts.
struct Canvas {
  double row_height = 0;
  int column_width = 150, left = 40, top = 70, tree_height = 0, width = 0, height = 0;
  cv::Point at(const TreeLayout& layout, int64_t id) const {
    return {left + layout.column[id] * column_width, top + static_cast<int>(layout.row[id] * row_height)};
  }
};

void draw_legend(cv::Mat& image, const Canvas& canvas, double low, double high) {
  const int x = canvas.width - 200, y = canvas.top, bar = std::min(200, std::max(60, canvas.tree_height));
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  const cv::Scalar black(0, 0, 0);
  for (int i = 0; i < bar; ++i)
    cv::line(image, {x, y + i}, {x + 16, y + i}, colour_of(high - (high - low) * i / std::max(1, bar - 1), low, high));
  cv::putText(image, fmt::format("{:.4g}", high), {x + 22, y + 10}, font, 0.4, black, 1, cv::LINE_AA);
  cv::putText(image, fmt::format("{:.4g}", low), {x + 22, y + bar}, font, 0.4, black, 1, cv::LINE_AA);
  cv::putText(image, "score (backed up,", {x, y + bar + 22}, font, 0.4, black, 1, cv::LINE_AA);
  cv::putText(image, "else Q)", {x, y + bar + 38}, font, 0.4, black, 1, cv::LINE_AA);
  const int keys = y + bar + 64;
  cv::circle(image, {x + 8, keys}, 5, {120, 120, 120}, cv::FILLED, cv::LINE_AA);
  cv::putText(image, "state", {x + 22, keys + 4}, font, 0.4, black, 1, cv::LINE_AA);
  cv::rectangle(image, {x + 3, keys + 15}, {x + 13, keys + 25}, {120, 120, 120}, cv::FILLED);
  cv::putText(image, "action", {x + 22, keys + 24}, font, 0.4, black, 1, cv::LINE_AA);
  cv::rectangle(image, {x + 3, keys + 35}, {x + 13, keys + 45}, {120, 120, 120}, 1);
  cv::putText(image, "pruned (not in top J)", {x + 22, keys + 44}, font, 0.4, black, 1, cv::LINE_AA);
  cv::line(image, {x, keys + 60}, {x + 16, keys + 60}, {0, 0, 220}, 3, cv::LINE_AA);
  cv::putText(image, "chosen path", {x + 22, keys + 64}, font, 0.4, black, 1, cv::LINE_AA);
}

void draw_nodes(cv::Mat& image, const Canvas& canvas, const TreeLayout& layout,
                const std::vector<search::TreeNode>& nodes, double low, double high) {
  const int radius = std::clamp(static_cast<int>(canvas.row_height / 2) - 1, 1, 6);
  for (const auto& node : nodes) {
    if (node.parent < 0) continue;
    const bool chosen = node.chosen && nodes[node.parent].chosen;
    cv::line(image, canvas.at(layout, node.parent), canvas.at(layout, node.id),
             chosen ? cv::Scalar(0, 0, 220) : cv::Scalar(200, 200, 200), chosen ? 3 : 1, cv::LINE_AA);
  }
  for (const auto& node : nodes) {
    const auto score = colour_score(node);
    const auto colour = score ? colour_of(*score, low, high) : cv::Scalar(170, 170, 170);
    const auto centre = canvas.at(layout, node.id);
    const int fill = node.kept.value_or(true) ? cv::FILLED : 1;
    if (node.is_action)
      cv::rectangle(image, centre - cv::Point(radius, radius), centre + cv::Point(radius, radius), colour, fill);
    else
      cv::circle(image, centre, radius, colour, fill, cv::LINE_AA);
    if (node.chosen) cv::circle(image, centre, radius + 2, {0, 0, 220}, 2, cv::LINE_AA);
  }
}

void write_tree_png(const TreeDiagnosis& diagnosis, const std::string& path) {
  const auto& nodes = diagnosis.tree.nodes;
  const auto layout = lay_out(nodes);
  double low = std::numeric_limits<double>::infinity(), high = -low;
  for (const auto& node : nodes)
    if (const auto score = colour_score(node)) low = std::min(low, *score), high = std::max(high, *score);
  if (!(low <= high)) low = 0, high = 1;  // no node has a finite score
  Canvas canvas;
  canvas.row_height = std::clamp(1200.0 / std::max(1, layout.leaves), 3.0, 24.0);
  canvas.tree_height = static_cast<int>(canvas.row_height * std::max(0, layout.leaves - 1));
  canvas.width = canvas.left + std::max(1, layout.columns - 1) * canvas.column_width + 260;
  canvas.height = canvas.top + std::max(canvas.tree_height, 320) + 60;
  cv::Mat image(canvas.height, canvas.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const auto& p = diagnosis.tree.params;
  const auto title = fmt::format("seed {} step {}: root action {} chosen (N {} K {} D {} J {} N_leaf {})",
                                 diagnosis.seed, diagnosis.step, diagnosis.tree.chosen_root, p.n, p.k, p.depth,
                                 p.beam, p.n_leaf);
  cv::putText(image, title, {canvas.left, 30}, cv::FONT_HERSHEY_SIMPLEX, 0.55, {0, 0, 0}, 1, cv::LINE_AA);
  for (int c = 0; c < layout.columns; ++c)
    cv::putText(image, fmt::format("{}{}", c % 2 == 0 ? "s" : "a", c / 2),
                {canvas.left + c * canvas.column_width - 8, canvas.top - 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5,
                {0, 0, 0}, 1, cv::LINE_AA);
  draw_nodes(image, canvas, layout, nodes, low, high);
  draw_legend(image, canvas, low, high);
  std::vector<uchar> png;
  if (!cv::imencode(".png", image, png)) throw std::runtime_error("could not encode the tree as PNG");
  write_file_atomically(path, std::string(png.begin(), png.end()));
}

}  // namespace

TreeDiagnosis diagnose_tree(QwmPolicy& policy, const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                            const TreeDiagnoseOptions& options) {
  if (!policy.search_active(ActMode::Eval))
    throw std::invalid_argument("diagnose --tree: the search is off at evaluation (search.at): there is no tree");
  if (options.step < 0) throw std::invalid_argument(fmt::format("diagnose --tree: --step {} is negative", options.step));
  EvalOptions eval;
  eval.episodes = 1, eval.parallel = 1, eval.seed = options.seed;
  search::TreeTrace trace;
  TreeDiagnosis out;
  out.seed = options.seed, out.step = options.step;
  int steps = 0;
  const SimulatorBatchActor act = [&](const torch::Tensor& states, const torch::Tensor& simulator_states,
                                      const std::vector<int>& episodes) {
    const bool traced = steps++ == options.step;
    policy.set_tree_trace(traced ? &trace : nullptr);
    const auto action = policy.act(states, ActMode::Eval, {episodes.begin(), episodes.end()}, simulator_states);
    policy.set_tree_trace(nullptr);
    if (traced) out.executed_action = row_values(action[0]);
    return action;
  };
  // The generator and the planner as evaluate() sets them: the episode qwm eval plays.
  auto& generator = policy.agent().generator();
  const auto saved_state = generator.get_state();
  generator.set_current_seed(options.seed);
  policy.reset_planner();
  try {
    if (policy.needs_simulator_states()) run_episodes_with_simulator_states(make_env, obs_keys, eval, act);
    else run_episodes(make_env, obs_keys, eval, [&](const torch::Tensor& s, const std::vector<int>& e) { return act(s, {}, e); });
  } catch (...) {
    policy.set_tree_trace(nullptr);
    generator.set_state(saved_state);
    throw;
  }
  generator.set_state(saved_state);
  policy.reset_planner();
  if (out.executed_action.empty())
    throw std::invalid_argument(fmt::format("diagnose --tree: the episode of seed {} ended after {} steps, before --step {}",
                                            options.seed, steps, options.step));
  if (!trace.result.candidates.defined())
    throw std::invalid_argument("diagnose --tree: the decision was not made by the tree search (search.planner tree)");
  out.tree = search::decision_tree(trace, 0);
  return out;
}

TreeDiagnosis diagnose_tree_of_run(const std::string& run_dir, const std::vector<std::string>& overrides,
                                   const TreeDiagnoseOptions& options) {
  auto run = load_run_agent(run_dir, overrides, options.checkpoint);
  apply_search_switch(run.config, "on");
  if (run.config.search.planner != search::PlannerKind::Tree)
    throw std::invalid_argument(fmt::format("diagnose --tree: the run's planner is {}; the tree is search.planner tree's",
                                            search::to_string(run.config.search.planner)));
  auto policy = make_policy(run.config, *run.agent, run.state_dim, run.action_dim);
  return diagnose_tree(*policy, task_env_factory(run.config), run.config.replay.obs_keys, options);
}

nlohmann::json tree_to_json(const TreeDiagnosis& diagnosis) {
  const auto& tree = diagnosis.tree;
  nlohmann::json nodes = nlohmann::json::array();
  for (const auto& node : tree.nodes) nodes.push_back(node_json(node));
  const auto& chosen = tree.nodes.at(static_cast<size_t>(1 + tree.chosen_root));
  return {{"seed", diagnosis.seed},
          {"step", diagnosis.step},
          {"params", params_json(tree.params)},
          {"chosen_root", tree.chosen_root},
          {"chosen_action", chosen.action},
          {"chosen_score", optional_json(chosen.backed_up)},
          {"executed_action", diagnosis.executed_action},
          {"chosen_path", tree.chosen_path},
          {"nodes", nodes}};
}

void write_tree_diagnosis(const TreeDiagnosis& diagnosis, const std::string& dir) {
  fs::create_directories(dir);
  write_file_atomically((fs::path(dir) / "tree.json").string(), tree_to_json(diagnosis).dump(1) + "\n");
  write_tree_png(diagnosis, (fs::path(dir) / "tree.png").string());
}

}  // namespace qwm
