#include "search/tree_search.h"

#include <c10/core/InferenceMode.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "search/aggregate.h"

namespace qwm::search {
namespace {

std::string shape_string(const torch::Tensor& t) {
  return fmt::format("[{}]", fmt::join(t.sizes(), ", "));
}

// A critic output for m states x n actions must be [m * n]; returned as [m, n].
torch::Tensor check_q(const torch::Tensor& q, int64_t m, int64_t n) {
  if (q.dim() != 1 || q.size(0) != m * n) {
    throw std::runtime_error(fmt::format(
        "search: the critic returned {} for {} state-action pairs; expected [{}]",
        shape_string(q), m * n, m * n));
  }
  return q.view({m, n});
}

}  // namespace

TreeSearch::TreeSearch(const SearchParams& params, const SearchModels& models)
    : params_(params), models_(models) {
  params_.validate();
  models_.check();
}

torch::Tensor TreeSearch::sample(const State& states, int64_t n, at::Generator& generator) const {
  const int64_t m = states.batch_size();
  auto actions = models_.sampler->sample(states, n, generator);
  if (actions.dim() != 3 || actions.size(0) != m || actions.size(1) != n) {
    throw std::runtime_error(fmt::format(
        "search: the action sampler returned {} for {} states and n = {}; expected [{}, {}, A]",
        shape_string(actions), m, n, m, n));
  }
  return actions;
}

State TreeSearch::next_states(const State& states, const torch::Tensor& actions,
                              at::Generator& generator) const {
  const int64_t m = states.batch_size();
  const bool collapse = params_.collapse_deterministic && models_.world_model->is_deterministic();
  const int64_t k = collapse ? 1 : params_.k;
  State next = models_.world_model->step(states, actions, k, generator);
  for (const auto& t : next.tensors) {
    if (t.dim() < 2 || t.size(0) != m || t.size(1) != k) {
      throw std::runtime_error(fmt::format(
          "search: the world model returned a member of shape {} for {} rows and k = {}; "
          "expected [{}, {}, ...]",
          shape_string(t), m, k, m, k));
    }
  }
  State flat = next.flatten_batch(2);
  return collapse && params_.k > 1 ? flat.repeat_interleave(params_.k) : flat;
}

torch::Tensor TreeSearch::q_values(const State& states, const torch::Tensor& actions) const {
  const int64_t m = actions.size(0), n = actions.size(1);
  return check_q(models_.critic->q(states.repeat_interleave(n), actions.flatten(0, 1)), m, n);
}

torch::Tensor TreeSearch::rewards(const State& states, const torch::Tensor& actions) const {
  const int64_t m = actions.size(0), n = actions.size(1);
  if (models_.reward == nullptr) return torch::zeros({m, n}, actions.options());
  auto r = models_.reward->reward(states.repeat_interleave(n), actions.flatten(0, 1));
  if (r.dim() != 1 || r.size(0) != m * n) {
    throw std::runtime_error(fmt::format(
        "search: the reward model returned {} for {} state-action pairs; expected [{}]",
        shape_string(r), m * n, m * n));
  }
  return r.view({m, n});
}

torch::Tensor TreeSearch::root_candidates(const State& root, const torch::Tensor& anchor,
                                          at::Generator& generator) const {
  const int64_t batch = root.batch_size();
  if (!params_.anchor) {
    if (anchor.defined())
      throw std::invalid_argument("search: an anchor action was given but search.anchor is off");
    return sample(root, params_.n, generator);
  }
  if (!anchor.defined() || anchor.dim() != 2 || anchor.size(0) != batch) {
    throw std::invalid_argument(fmt::format(
        "search: search.anchor needs the policy's action [{}, A] for {} states, got {}", batch,
        batch, anchor.defined() ? shape_string(anchor) : std::string("none")));
  }
  const auto first = anchor.unsqueeze(1);
  if (params_.n == 1) return first.clone();
  const auto sampled = sample(root, params_.n - 1, generator);
  if (sampled.size(2) != anchor.size(1)) {
    throw std::invalid_argument(fmt::format(
        "search: the anchor action has {} dims but the sampler proposes {}", anchor.size(1),
        sampled.size(2)));
  }
  return torch::cat({first.to(sampled.options()), sampled}, 1);
}

SearchResult TreeSearch::search(const State& root, at::Generator& generator,
                                const torch::Tensor& anchor, TreeTrace* trace) const {
  c10::InferenceMode inference;
  root.check(1);
  const int64_t batch = root.batch_size();
  if (batch == 0) throw std::invalid_argument("search: the root state batch is empty");

  SearchResult result;
  result.candidates = root_candidates(root, anchor, generator);  // [B, N, A]
  // The root Q with the critic's spread, in one critic call (the margin gate needs both).
  const int64_t n = params_.n;
  const auto root_estimate = models_.critic->q_with_spread(
      root.repeat_interleave(n), result.candidates.flatten(0, 1));
  result.q = check_q(root_estimate.q, batch, n);  // [B, N]
  if (root_estimate.spread.defined()) result.spread = check_q(root_estimate.spread, batch, n);
  if (params_.depth == 0) {
    result.scores = result.q.clone();  // D = 0: best-of-N by Q
  } else {
    const auto r0 = rewards(root, result.candidates);
    if (trace != nullptr && models_.reward != nullptr) trace->root_reward = r0;
    result.scores = params_.beam == 0
                        ? full_tree_scores(root, result.candidates, result.q, r0, generator, trace)
                        : beam_scores(root, result.candidates, result.q, r0, generator, trace);
  }
  result.index = select_root(result.scores, params_.select, generator, &result.all_nan);
  if (params_.anchor) result.index = gate_override(result.index, result.scores, result.spread, params_.margin);
  result.action =
      result.candidates.gather(1, result.index.view({batch, 1, 1}).expand(
                                      {batch, 1, result.candidates.size(2)}))
          .squeeze(1);
  if (trace != nullptr) {
    trace->params = params_;
    trace->root_state = root[0];
    trace->result = result;
  }
  return result;
}

// Full tree: expand every layer forward (one batched call per network and depth), then fold the
// recursion V(d) = combine(agg_node Q, agg_node agg_branch [r + lambda V(d+1)]) backwards.
torch::Tensor TreeSearch::full_tree_scores(const State& root, const torch::Tensor& actions,
                                           const torch::Tensor& q0, const torch::Tensor& r0,
                                           at::Generator& generator, TreeTrace* trace) const {
  const int64_t batch = root.batch_size(), n = params_.n, k = params_.k, depth = params_.depth;
  // Layer d (1 <= d < D) holds M_d = B * (N K)^d states; layer_q/r[d] are [M_d, N].
  std::vector<torch::Tensor> layer_q(depth), layer_r(depth);
  State states = root.repeat_interleave(n);
  torch::Tensor layer_actions = actions.flatten(0, 1);
  for (int64_t d = 1; d < depth; ++d) {
    states = next_states(states, layer_actions, generator);
    const auto a = sample(states, n, generator);
    layer_q[d] = q_values(states, a);
    layer_r[d] = rewards(states, a);
    if (trace != nullptr)  // every candidate goes on; V(d) is filled in by the fold below
      trace->layers.push_back({states[0], a, layer_q[d], models_.reward != nullptr ? layer_r[d] : torch::Tensor(), {},
                               torch::arange(a.size(0) * n, a.options().dtype(torch::kLong)), {}});
    states = states.repeat_interleave(n);
    layer_actions = a.flatten(0, 1);
  }
  states = next_states(states, layer_actions, generator);
  // value: V(d) of every state of layer d, starting with the leaves V(D) = agg_leaf Q.
  const auto leaf_actions = sample(states, params_.n_leaf, generator);
  const auto leaf_q = q_values(states, leaf_actions);
  auto value = aggregate(leaf_q, 1, params_.agg_leaf);
  if (trace != nullptr) trace->layers.push_back({states[0], leaf_actions, leaf_q, {}, {}, {}, value});
  for (int64_t d = depth - 1; d >= 1; --d) {
    const int64_t m = layer_q[d].size(0);
    const auto inner = layer_r[d].unsqueeze(2) + params_.lambda * value.view({m, n, k});
    const auto v_r = aggregate(aggregate(inner, 2, params_.agg_branch), 1, params_.agg_node);
    const auto v_q = aggregate(layer_q[d], 1, params_.agg_node);
    value = combine_values(v_q, v_r, params_.combine, params_.alpha);
    if (trace != nullptr) trace->layers[d - 1].value = value;
  }
  const auto look_ahead =
      r0 + aggregate(params_.lambda * value.view({batch, n, k}), 2, params_.agg_branch);
  return combine_values(q0, look_ahead, params_.combine, params_.alpha);
}

// Beam: every root action keeps its own top-J paths by the discounted path sum.
torch::Tensor TreeSearch::beam_scores(const State& root, const torch::Tensor& actions,
                                      const torch::Tensor& q0, const torch::Tensor& r0,
                                      at::Generator& generator, TreeTrace* trace) const {
  const int64_t batch = root.batch_size(), n = params_.n, k = params_.k, depth = params_.depth;
  const int64_t roots = batch * n;
  const auto long_options = actions.options().dtype(torch::kLong);
  // Live paths, `paths` per root action, flat in (root, path) order: the state and action each
  // path ends in, and its accumulated score Sigma.
  int64_t paths = 1;
  State path_states = root.repeat_interleave(n);
  torch::Tensor path_actions = actions.flatten(0, 1);
  torch::Tensor sigma = torch::zeros({roots}, q0.options());
  const double neg_inf = -std::numeric_limits<double>::infinity();
  for (int64_t d = 1; d < depth; ++d) {
    const State states = next_states(path_states, path_actions, generator);  // (root, path, k)
    const auto a = sample(states, n, generator);                             // [R P K, N, A]
    const double discount = std::pow(params_.lambda, static_cast<double>(d));
    const auto q = q_values(states, a), r = rewards(states, a);
    const auto gain = q + r;                                                 // [R P K, N]
    const int64_t per_root = paths * k * n;
    const auto score = (sigma.view({roots, paths, 1}) +
                        discount * gain.view({roots, paths, k * n})).view({roots, per_root});
    const int64_t survivors = std::min(params_.beam, per_root);
    // NaN ranks below every number; a stable sort breaks ties by the lower candidate index.
    const auto key = torch::where(torch::isnan(score), torch::full_like(score, neg_inf), score);
    const auto order = std::get<1>(torch::sort(key, /*stable=*/true, /*dim=*/1,
                                               /*descending=*/true))
                           .narrow(1, 0, survivors);
    const auto chosen =
        (order + torch::arange(roots, long_options).unsqueeze(1) * per_root).flatten();
    if (trace != nullptr)
      trace->layers.push_back({states[0], a, q, models_.reward != nullptr ? r : torch::Tensor(), score.view({-1, n}),
                               chosen, {}});
    sigma = score.flatten().index_select(0, chosen);
    path_actions = a.flatten(0, 1).index_select(0, chosen);
    path_states = states.index_select(chosen.div(n, "floor"));
    paths = survivors;
  }
  const State leaves = next_states(path_states, path_actions, generator);  // (root, path, k)
  const auto leaf_actions = sample(leaves, params_.n_leaf, generator);
  const auto leaf_q = q_values(leaves, leaf_actions);
  const auto leaf_state_value = aggregate(leaf_q, 1, params_.agg_leaf);  // [R P K]
  const auto leaf_value = aggregate(leaf_state_value.view({roots * paths, k}), 1, params_.agg_branch);
  const double discount = std::pow(params_.lambda, static_cast<double>(depth));
  const auto path_value = (sigma + discount * leaf_value).view({roots, paths});
  if (trace != nullptr) {
    trace->layers.push_back({leaves[0], leaf_actions, leaf_q, {}, {}, {}, leaf_state_value});
    trace->path_value = path_value;
  }
  const auto look_ahead = r0 + aggregate(path_value, 1, params_.agg_node).view({batch, n});
  return combine_values(q0, look_ahead, params_.combine, params_.alpha);
}

// Per root state: N sampler and N critic rows at the root; then at each depth d the world model
// steps the N x (paths per root action) live paths (k_eff rows each), and the sampler and the
// critic see every resulting state with N actions (N_leaf at depth D).
int64_t network_rows(const SearchParams& p, bool deterministic_world_model) {
  const int64_t k_eff = deterministic_world_model && p.collapse_deterministic ? 1 : p.k;
  int64_t rows = 2 * p.n, paths = 1;
  for (int64_t d = 1; d <= p.depth; ++d) {
    rows += p.n * paths * k_eff;
    const int64_t actions = d == p.depth ? p.n_leaf : p.n;
    rows += 2 * p.n * paths * p.k * actions;
    if (d < p.depth) paths = p.beam > 0 ? std::min(p.beam, paths * p.k * p.n) : paths * p.k * p.n;
  }
  return rows;
}

}  // namespace qwm::search
