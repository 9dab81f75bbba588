#include "search/gumbel_search.h"

#include <c10/core/InferenceMode.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include <stdexcept>
#include <vector>

#include "search/sequential_halving.h"

namespace qwm::search {
namespace {

State gather_state(const std::vector<torch::Tensor>& members, const torch::Tensor& b, const torch::Tensor& node) {
  std::vector<torch::Tensor> out;
  for (const auto& m : members) out.push_back(m.index({b, node}));
  return State(std::move(out));
}

// The search below the B roots, C slots per root: slots 0 .. m-1 are the root's arms, the rest are
// allocated inner_samples at a time when a node is expanded. A simulation takes mctx's steps:
// select (walk down from an arm to a node never evaluated, expanding the nodes it passes that have
// no children yet), evaluate that node with the models, and back its return up the walk.
class SearchTree {
 public:
  SearchTree(const GumbelParams& params, const SearchModels& models, const State& root, const torch::Tensor& arms);

  // One simulation of each listed arm (arms [B, k], distinct per row: their subtrees are disjoint):
  // the arms' simulated returns [B, k].
  torch::Tensor simulate(const torch::Tensor& arms, at::Generator& generator) {
    const Walk walk = select(arms, generator);
    const auto value = evaluate(walk, generator);
    return back_up(walk, value).view({batch_, walk.k});
  }

 private:
  // One walk per (root, listed arm) row, R = B k rows.
  struct Walk {
    int64_t k = 0;                    // walks per root
    torch::Tensor b;                  // [R] int64: the root of each row
    torch::Tensor node;               // [R] int64: where it stands
    torch::Tensor walking;            // [R] bool: its node is evaluated, so it goes on down
    std::vector<torch::Tensor> path;  // [R] int64 per depth: the nodes passed, -1 once it ended
  };
  Walk select(const torch::Tensor& arms, at::Generator& generator);
  void expand(const Walk& walk, at::Generator& generator);
  torch::Tensor child_to_visit(const Walk& walk) const;
  torch::Tensor evaluate(const Walk& walk, at::Generator& generator);
  State parent_states(const Walk& walk) const;
  void store(const Walk& walk, const State& next, const torch::Tensor& reward, const torch::Tensor& value);
  torch::Tensor back_up(const Walk& walk, const torch::Tensor& value);

  const GumbelParams& params_;
  const SearchModels& models_;
  const State& root_;
  int64_t batch_, capacity_;
  torch::TensorOptions options_, long_options_;
  torch::Tensor action_;       // [B, C, A]
  torch::Tensor parent_;       // [B, C] int64, -1: the root
  torch::Tensor first_child_;  // [B, C] int64, -1: not expanded
  torch::Tensor evaluated_;    // [B, C] bool
  torch::Tensor reward_, value_, value_sum_;  // [B, C]: r(parent, action), V(node), sum of returns
  torch::Tensor visits_;       // [B, C] float
  torch::Tensor used_;         // [B] int64: slots taken
  std::vector<torch::Tensor> states_;  // members [B, C, ...], allocated at the first evaluation
};

SearchTree::SearchTree(const GumbelParams& params, const SearchModels& models, const State& root,
                       const torch::Tensor& arms)
    : params_(params), models_(models), root_(root), batch_(root.batch_size()) {
  const int64_t m = params.root_samples, A = arms.size(2);
  // Every simulation evaluates one node and expands at most one; halving may overrun its budget by
  // up to m + m/2 + ... < 2m simulations.
  capacity_ = m + params.inner_samples * (params.simulations + 2 * m);
  options_ = arms.options();
  long_options_ = options_.dtype(torch::kLong);
  action_ = torch::zeros({batch_, capacity_, A}, options_);
  action_.narrow(1, 0, m).copy_(arms);
  parent_ = torch::full({batch_, capacity_}, -1, long_options_);
  first_child_ = torch::full({batch_, capacity_}, -1, long_options_);
  evaluated_ = torch::zeros({batch_, capacity_}, options_.dtype(torch::kBool));
  reward_ = torch::zeros({batch_, capacity_}, options_);
  value_ = torch::zeros({batch_, capacity_}, options_);
  value_sum_ = torch::zeros({batch_, capacity_}, options_);
  visits_ = torch::zeros({batch_, capacity_}, options_);
  used_ = torch::full({batch_}, m, long_options_);
}

// From each listed arm down through evaluated nodes, expanding on the way, to the first node not
// evaluated yet (the arm itself when it is not).
SearchTree::Walk SearchTree::select(const torch::Tensor& arms, at::Generator& generator) {
  Walk walk;
  walk.k = arms.size(1);
  walk.b = torch::arange(batch_, long_options_).repeat_interleave(walk.k);
  walk.node = arms.reshape({batch_ * walk.k});
  walk.path.push_back(walk.node);
  walk.walking = evaluated_.index({walk.b, walk.node});
  for (int64_t depth = 0; walk.walking.any().item<bool>(); ++depth) {
    if (depth > capacity_) throw std::logic_error("gumbel search: a walk did not end");
    expand(walk, generator);
    const auto next = child_to_visit(walk);
    walk.node = torch::where(walk.walking, next, walk.node);
    walk.path.push_back(torch::where(walk.walking, next, torch::full_like(next, -1)));
    walk.walking = walk.walking & evaluated_.index({walk.b, walk.node});
  }
  return walk;
}

// The walking rows at nodes without children draw inner_samples policy actions at their states.
void SearchTree::expand(const Walk& walk, at::Generator& generator) {
  const auto expanding = walk.walking & first_child_.index({walk.b, walk.node}).lt(0);
  if (!expanding.any().item<bool>()) return;
  const int64_t inner = params_.inner_samples;
  const auto rows = expanding.nonzero().reshape({-1});
  const auto eb = walk.b.index({rows}), en = walk.node.index({rows});
  const auto drawn = models_.sampler->sample(gather_state(states_, eb, en), inner, generator);  // [E, inner, A]
  // Rows of one root take consecutive blocks of slots after its used ones.
  const auto per_root = expanding.view({batch_, walk.k});
  const auto rank = (per_root.to(torch::kLong).cumsum(1) - 1).reshape({-1}).index({rows});
  const auto start = used_.index({eb}) + inner * rank;
  const auto slots = start.unsqueeze(1) + torch::arange(inner, long_options_).unsqueeze(0);  // [E, inner]
  const auto sb = eb.unsqueeze(1).expand_as(slots);
  action_.index_put_({sb, slots}, drawn);
  parent_.index_put_({sb, slots}, en.unsqueeze(1).expand_as(slots));
  first_child_.index_put_({eb, en}, start);
  used_ += per_root.sum(1) * inner;
}

// Gumbel MuZero's deterministic choice among the children of each row's node:
// argmax pi'(c) - N(c) / (1 + sum N), pi' = softmax(sigma(completed Q)), an unvisited child's Q
// completed by the node's own V.
torch::Tensor SearchTree::child_to_visit(const Walk& walk) const {
  const auto children = first_child_.index({walk.b, walk.node}).clamp_min(0).unsqueeze(1) +
                        torch::arange(params_.inner_samples, long_options_).unsqueeze(0);  // [R, inner]
  const auto cb = walk.b.unsqueeze(1).expand_as(children);
  const auto n = visits_.index({cb, children});
  const auto q = torch::where(n > 0, value_sum_.index({cb, children}) / n.clamp_min(1),
                              value_.index({walk.b, walk.node}).unsqueeze(1).expand_as(n));
  const auto sigma = (params_.c_visit + n.amax(1, true)) * params_.c_scale * q;
  const auto improved = torch::softmax(sigma, 1);
  const auto pick = (improved - n / (1 + n.sum(1, true))).argmax(1, true);
  return children.gather(1, pick).squeeze(1);
}

// Every walk's last node, one call of each model for all rows: s' = world_model(s, a), r(s, a)
// and V(s') = Q(s', a'), a' one policy draw. Returns V [R].
torch::Tensor SearchTree::evaluate(const Walk& walk, at::Generator& generator) {
  const State parents = parent_states(walk);
  const auto actions = action_.index({walk.b, walk.node});
  const State next = models_.world_model->step(parents, actions, 1, generator).flatten_batch(2);
  const auto reward = models_.reward ? models_.reward->reward_given_next(parents, actions, next)
                                     : torch::zeros({walk.b.size(0)}, options_);
  // A state value (EZ-V2's V(z')) reads no action, so none is drawn for it.
  const auto leaf_actions =
      models_.critic->reads_actions() ? models_.sampler->sample(next, 1, generator).select(1, 0) : torch::Tensor();
  const auto value = models_.critic->q(next, leaf_actions);
  store(walk, next, reward, value);
  return value;
}

// The state each row's node was reached from: the root for an arm, else its parent's.
State SearchTree::parent_states(const Walk& walk) const {
  const auto parent = parent_.index({walk.b, walk.node});
  const auto at_root = parent.lt(0);
  std::vector<torch::Tensor> members;
  for (size_t i = 0; i < root_.size(); ++i) {
    auto from_root = root_[i].index_select(0, walk.b);
    if (!states_.empty()) {
      const auto from_tree = states_[i].index({walk.b, parent.clamp_min(0)});
      auto mask = at_root;
      while (mask.dim() < from_root.dim()) mask = mask.unsqueeze(-1);
      from_root = torch::where(mask, from_root, from_tree);
    }
    members.push_back(from_root);
  }
  return State(std::move(members));
}

void SearchTree::store(const Walk& walk, const State& next, const torch::Tensor& reward, const torch::Tensor& value) {
  if (states_.empty())
    for (size_t i = 0; i < next.size(); ++i) {
      auto shape = next[i].sizes().vec();
      shape.insert(shape.begin() + 1, capacity_);
      shape[0] = batch_;
      states_.push_back(torch::zeros(shape, next[i].options()));
    }
  for (size_t i = 0; i < next.size(); ++i) states_[i].index_put_({walk.b, walk.node}, next[i]);
  reward_.index_put_({walk.b, walk.node}, reward);
  value_.index_put_({walk.b, walk.node}, value);
  evaluated_.index_put_({walk.b, walk.node}, torch::ones({walk.b.size(0)}, options_.dtype(torch::kBool)));
}

// r + gamma G from the evaluated node up to the arm, added to the return sum and the visits of
// every node on the way. Returns each walk's return at its arm [R].
torch::Tensor SearchTree::back_up(const Walk& walk, const torch::Tensor& value) {
  auto G = torch::zeros({walk.b.size(0)}, options_);
  for (int64_t d = static_cast<int64_t>(walk.path.size()) - 1; d >= 0; --d) {
    const auto at = walk.path[d];
    const auto valid = at.ge(0);
    const auto idx = at.clamp_min(0);
    const auto below = torch::where(idx.eq(walk.node), value, G);
    G = torch::where(valid, reward_.index({walk.b, idx}) + params_.discount * below, G);
    const auto rows = valid.nonzero().reshape({-1});
    const auto vb = walk.b.index({rows}), vn = idx.index({rows});
    value_sum_.index_put_({vb, vn}, G.index({rows}), /*accumulate=*/true);
    visits_.index_put_({vb, vn}, torch::ones({rows.size(0)}, options_), /*accumulate=*/true);
  }
  return G;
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

torch::Tensor GumbelPlanner::draw_arms(const State& root, const torch::Tensor& anchor, at::Generator& generator) const {
  const int64_t m = params_.root_samples, kept = params_.policy_samples;
  auto arms = models_.sampler->sample(root, m, generator);  // [B, m, A]
  if (kept < m) {
    const auto centre = arms.mean(1, /*keepdim=*/true);
    const auto widened = (centre + params_.widen * (arms - centre)).clamp(-1, 1);
    arms = torch::cat({arms.narrow(1, 0, kept), widened.narrow(1, kept, m - kept)}, 1);
  }
  if (anchor.defined()) arms.select(1, 0).copy_(anchor.to(arms.options()));
  return arms;
}

SearchResult GumbelPlanner::plan(const State& root, at::Generator& generator, const PlanContext& context) {
  c10::InferenceMode guard;
  root.check();
  const int64_t B = root.batch_size(), m = params_.root_samples;
  const auto arms = draw_arms(root, context.anchor, generator);
  SearchTree tree(params_, models_, root, arms);
  const Simulate simulate = [&](const torch::Tensor& chosen) { return tree.simulate(chosen, generator); };

  SequentialHalvingParams halving;
  halving.simulations = params_.simulations;
  halving.c_visit = params_.c_visit;
  halving.c_scale = params_.c_scale;
  const auto opts = arms.options();
  const auto logits = torch::zeros({B, m}, opts);  // sampled arms: uniform prior logits
  const auto gumbel = context.explore && params_.noise ? gumbel_noise({B, m}, opts, generator) : torch::zeros({B, m}, opts);
  const auto halved = sequential_halving(logits, gumbel, simulate, halving);

  SearchResult result;
  result.index = halved.chosen;
  result.candidates = arms;
  result.action = arms.gather(1, halved.chosen.view({B, 1, 1}).expand({B, 1, arms.size(2)})).squeeze(1);
  result.scores = halved.score;
  result.q = halved.q;
  result.visits = halved.visits;
  result.all_nan = torch::zeros({B}, opts.dtype(torch::kBool));
  return result;
}

}  // namespace qwm::search
