#include "search/gumbel_search.h"

#include <c10/core/InferenceMode.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include <stdexcept>
#include <vector>

#include "search/sequential_halving.h"

namespace qwm::search {
namespace {

// The nodes below the B roots, C slots per root: slots 0 .. m-1 are the root's arms, the rest are
// allocated inner_samples at a time when a node is expanded.
struct Tree {
  torch::Tensor action;      // [B, C, A]
  torch::Tensor parent;      // [B, C] int64, -1: the root
  torch::Tensor first_child;  // [B, C] int64, -1: not expanded
  torch::Tensor evaluated;   // [B, C] bool
  torch::Tensor reward, value, value_sum;  // [B, C]: r(parent, action), V(node), sum of returns
  torch::Tensor visits;      // [B, C] float
  torch::Tensor used;        // [B] int64: slots taken
  std::vector<torch::Tensor> states;  // members [B, C, ...], allocated at the first evaluation
};

State gather_state(const std::vector<torch::Tensor>& members, const torch::Tensor& b, const torch::Tensor& node) {
  std::vector<torch::Tensor> out;
  for (const auto& m : members) out.push_back(m.index({b, node}));
  return State(std::move(out));
}

}  // namespace

GumbelPlanner::GumbelPlanner(const GumbelParams& params, const SearchModels& models) : params_(params), models_(models) {
  params_.validate();
  models_.check();
}

torch::Tensor improved_policy(const torch::Tensor& q, const torch::Tensor& visits, double c_visit, double c_scale) {
  const auto n = visits.to(q.dtype());
  const auto visited = n.gt(0);
  const auto mean_q = (q * visited).sum(1, true) / visited.sum(1, true).clamp_min(1);
  const auto completed = torch::where(visited, q, mean_q);
  return torch::softmax((c_visit + std::get<0>(n.max(1, true))) * c_scale * completed, 1);
}

SearchResult GumbelPlanner::plan(const State& root, at::Generator& generator, const PlanContext& context) {
  c10::InferenceMode guard;
  root.check();
  const int64_t B = root.batch_size(), m = params_.root_samples, inner = params_.inner_samples;
  const double gamma = params_.discount;

  // The arms: policy draws, all but the first policy_samples widened about their mean.
  auto arms = models_.sampler->sample(root, m, generator);  // [B, m, A]
  if (params_.policy_samples < m) {
    const auto centre = arms.mean(1, /*keepdim=*/true);
    const auto widened = (centre + params_.widen * (arms - centre)).clamp(-1, 1);
    arms = torch::cat({arms.narrow(1, 0, params_.policy_samples), widened.narrow(1, params_.policy_samples, m - params_.policy_samples)}, 1);
  }
  if (context.anchor.defined()) arms.select(1, 0).copy_(context.anchor.to(arms.options()));
  const int64_t A = arms.size(2);

  // Every simulation evaluates one node and expands at most one; halving may overrun its budget by
  // up to m + m/2 + ... < 2m simulations.
  const int64_t capacity = m + inner * (params_.simulations + 2 * m);
  const auto opts = arms.options();
  const auto long_opts = opts.dtype(torch::kLong);
  Tree tree;
  tree.action = torch::zeros({B, capacity, A}, opts);
  tree.action.narrow(1, 0, m).copy_(arms);
  tree.parent = torch::full({B, capacity}, -1, long_opts);
  tree.first_child = torch::full({B, capacity}, -1, long_opts);
  tree.evaluated = torch::zeros({B, capacity}, opts.dtype(torch::kBool));
  tree.reward = torch::zeros({B, capacity}, opts);
  tree.value = torch::zeros({B, capacity}, opts);
  tree.value_sum = torch::zeros({B, capacity}, opts);
  tree.visits = torch::zeros({B, capacity}, opts);
  tree.used = torch::full({B}, m, long_opts);

  // One simulation of each listed arm (arms [B, k], distinct per row: their subtrees are disjoint).
  const Simulate simulate = [&](const torch::Tensor& chosen) {
    const int64_t k = chosen.size(1), R = B * k;
    const auto b = torch::arange(B, long_opts).repeat_interleave(k);
    auto node = chosen.reshape({R});
    std::vector<torch::Tensor> path{node};
    auto walking = tree.evaluated.index({b, node});
    for (int64_t depth = 0; walking.any().item<bool>(); ++depth) {
      if (depth > capacity) throw std::logic_error("gumbel search: a walk did not end");
      // Expand the walking rows at nodes without children: inner policy draws at their states.
      const auto expand = walking & tree.first_child.index({b, node}).lt(0);
      if (expand.any().item<bool>()) {
        const auto rows = expand.nonzero().reshape({-1});
        const auto eb = b.index({rows}), en = node.index({rows});
        const auto drawn = models_.sampler->sample(gather_state(tree.states, eb, en), inner, generator);  // [E, inner, A]
        // Rows of one root take consecutive blocks of slots after its used ones.
        const auto rank = (expand.view({B, k}).to(torch::kLong).cumsum(1) - 1).reshape({R}).index({rows});
        const auto start = tree.used.index({eb}) + inner * rank;
        const auto slots = start.unsqueeze(1) + torch::arange(inner, long_opts).unsqueeze(0);  // [E, inner]
        const auto sb = eb.unsqueeze(1).expand_as(slots);
        tree.action.index_put_({sb, slots}, drawn);
        tree.parent.index_put_({sb, slots}, en.unsqueeze(1).expand_as(slots));
        tree.first_child.index_put_({eb, en}, start);
        tree.used += expand.view({B, k}).sum(1) * inner;
      }
      // Descend: Gumbel MuZero's deterministic choice among the children.
      const auto children = tree.first_child.index({b, node}).clamp_min(0).unsqueeze(1) +
                            torch::arange(inner, long_opts).unsqueeze(0);  // [R, inner]
      const auto cb = b.unsqueeze(1).expand_as(children);
      const auto n = tree.visits.index({cb, children});
      const auto q = torch::where(n > 0, tree.value_sum.index({cb, children}) / n.clamp_min(1),
                                  tree.value.index({b, node}).unsqueeze(1).expand_as(n));
      const auto sigma = (params_.c_visit + n.amax(1, true)) * params_.c_scale * q;
      const auto improved = torch::softmax(sigma, 1);
      const auto pick = (improved - n / (1 + n.sum(1, true))).argmax(1, true);
      const auto next = children.gather(1, pick).squeeze(1);
      node = torch::where(walking, next, node);
      path.push_back(torch::where(walking, next, torch::full_like(next, -1)));
      walking = walking & tree.evaluated.index({b, node});
    }

    // Evaluate every walk's last node: one call of each model for all rows.
    const auto parent = tree.parent.index({b, node});
    const auto at_root = parent.lt(0);
    std::vector<torch::Tensor> parent_members;
    for (size_t i = 0; i < root.size(); ++i) {
      auto from_root = root[i].index_select(0, b);
      if (!tree.states.empty()) {
        const auto from_tree = tree.states[i].index({b, parent.clamp_min(0)});
        auto mask = at_root;
        while (mask.dim() < from_root.dim()) mask = mask.unsqueeze(-1);
        from_root = torch::where(mask, from_root, from_tree);
      }
      parent_members.push_back(from_root);
    }
    const State parents(std::move(parent_members));
    const auto actions = tree.action.index({b, node});
    const State next = models_.world_model->step(parents, actions, 1, generator).flatten_batch(2);
    const auto reward = models_.reward ? models_.reward->reward_given_next(parents, actions, next) : torch::zeros({R}, opts);
    // A state value (EZ-V2's V(z')) reads no action, so none is drawn for it.
    const auto leaf_actions =
        models_.critic->reads_actions() ? models_.sampler->sample(next, 1, generator).select(1, 0) : torch::Tensor();
    const auto value = models_.critic->q(next, leaf_actions);
    if (tree.states.empty())
      for (size_t i = 0; i < next.size(); ++i) {
        auto shape = next[i].sizes().vec();
        shape.insert(shape.begin() + 1, capacity);
        shape[0] = B;
        tree.states.push_back(torch::zeros(shape, next[i].options()));
      }
    for (size_t i = 0; i < next.size(); ++i) tree.states[i].index_put_({b, node}, next[i]);
    tree.reward.index_put_({b, node}, reward);
    tree.value.index_put_({b, node}, value);
    tree.evaluated.index_put_({b, node}, torch::ones({R}, opts.dtype(torch::kBool)));

    // Back up r + gamma G from the evaluated node to the arm.
    auto G = torch::zeros({R}, opts);
    for (int64_t d = static_cast<int64_t>(path.size()) - 1; d >= 0; --d) {
      const auto at = path[d];
      const auto valid = at.ge(0);
      const auto idx = at.clamp_min(0);
      const auto below = torch::where(idx.eq(node), value, G);
      G = torch::where(valid, tree.reward.index({b, idx}) + gamma * below, G);
      const auto rows = valid.nonzero().reshape({-1});
      const auto vb = b.index({rows}), vn = idx.index({rows});
      tree.value_sum.index_put_({vb, vn}, G.index({rows}), /*accumulate=*/true);
      tree.visits.index_put_({vb, vn}, torch::ones({rows.size(0)}, opts), /*accumulate=*/true);
    }
    return G.view({B, k});
  };

  SequentialHalvingParams halving;
  halving.simulations = params_.simulations;
  halving.c_visit = params_.c_visit;
  halving.c_scale = params_.c_scale;
  const auto logits = torch::zeros({B, m}, opts);
  const auto gumbel = context.explore && params_.noise ? gumbel_noise({B, m}, opts, generator) : torch::zeros({B, m}, opts);
  const auto halved = sequential_halving(logits, gumbel, simulate, halving);

  SearchResult result;
  result.index = halved.chosen;
  result.candidates = arms;
  result.action = arms.gather(1, halved.chosen.view({B, 1, 1}).expand({B, 1, A})).squeeze(1);
  result.scores = halved.score;
  result.q = halved.q;
  result.visits = halved.visits;
  result.all_nan = torch::zeros({B}, opts.dtype(torch::kBool));
  return result;
}

}  // namespace qwm::search
