#include "search/reference_search.h"

#include <c10/core/InferenceMode.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <vector>

#include "search/aggregate.h"

namespace qwm::search {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

bool any_nan(const std::vector<double>& v) {
  return std::any_of(v.begin(), v.end(), [](double x) { return std::isnan(x); });
}

// Scalar version of `aggregate`, NaN-propagating like the tensor one.
double aggregate_values(const std::vector<double>& v, const Aggregation& agg) {
  if (v.empty()) throw std::logic_error("aggregate of nothing");
  if (any_nan(v)) return kNaN;
  switch (agg.kind) {
    case Aggregation::Kind::Max: return *std::max_element(v.begin(), v.end());
    case Aggregation::Kind::Min: return *std::min_element(v.begin(), v.end());
    case Aggregation::Kind::Mean: return std::accumulate(v.begin(), v.end(), 0.0) / v.size();
    case Aggregation::Kind::Softmax: {
      double top = -std::numeric_limits<double>::infinity();
      for (double x : v) top = std::max(top, agg.beta * x);
      double weight_sum = 0.0, weighted = 0.0;
      for (double x : v) {
        const double w = std::exp(agg.beta * x - top);
        weight_sum += w;
        if (w != 0.0) weighted += w * x;
      }
      return weighted / weight_sum;
    }
    case Aggregation::Kind::LogSumExp: {
      double top = -std::numeric_limits<double>::infinity();
      for (double x : v) top = std::max(top, agg.beta * x);
      double sum = 0.0;
      for (double x : v) sum += std::exp(agg.beta * x - top);
      return (top + std::log(sum)) / agg.beta;
    }
  }
  throw std::logic_error("invalid Aggregation kind");
}

double combine_scalar(double v_q, double v_r, Combine combine, double alpha) {
  switch (combine) {
    case Combine::Sum: return v_q + v_r;
    case Combine::Mean: return (v_q + v_r) / 2.0;
    case Combine::Weighted: return alpha * v_q + (1.0 - alpha) * v_r;
  }
  throw std::logic_error("invalid Combine");
}

// Everything one node needs, for one environment; all calls see one row.
struct Node {
  const SearchParams& p;
  const SearchModels& m;
  at::Generator& generator;

  // n actions at a single state: [n, A].
  torch::Tensor actions(const State& s, int64_t n) const {
    return m.sampler->sample(s, n, generator)[0];
  }
  double q(const State& s, const torch::Tensor& action) const {
    return m.critic->q(s, action.unsqueeze(0)).item<double>();
  }
  double r(const State& s, const torch::Tensor& action) const {
    return m.reward == nullptr ? 0.0 : m.reward->reward(s, action.unsqueeze(0)).item<double>();
  }
  // The K next states of (s, a), each a one-row State.
  std::vector<State> next(const State& s, const torch::Tensor& action) const {
    const State all = m.world_model->step(s, action.unsqueeze(0), p.k, generator).flatten_batch(2);
    std::vector<State> out;
    for (int64_t i = 0; i < p.k; ++i) out.push_back(all.slice(i, i + 1));
    return out;
  }

  // V(d | s) of the full-tree recursion.
  double value(const State& s, int64_t d) const {
    if (d == p.depth) {
      const auto a = actions(s, p.n_leaf);
      std::vector<double> leaf_q;
      for (int64_t i = 0; i < p.n_leaf; ++i) leaf_q.push_back(q(s, a[i]));
      return aggregate_values(leaf_q, p.agg_leaf);
    }
    const auto a = actions(s, p.n);
    std::vector<double> node_q, node_r;
    for (int64_t i = 0; i < p.n; ++i) {
      const double r_i = r(s, a[i]);
      node_q.push_back(q(s, a[i]));
      std::vector<double> branches;
      for (const State& s_next : next(s, a[i])) {
        branches.push_back(r_i + p.lambda * value(s_next, d + 1));
      }
      node_r.push_back(aggregate_values(branches, p.agg_branch));
    }
    return combine_scalar(aggregate_values(node_q, p.agg_node),
                          aggregate_values(node_r, p.agg_node), p.combine, p.alpha);
  }

  // Q_ts of one root action by the full tree.
  double full_tree_score(const State& s0, const torch::Tensor& a0, double q0, double r0) const {
    std::vector<double> branches;
    for (const State& s1 : next(s0, a0)) branches.push_back(p.lambda * value(s1, 1));
    return combine_scalar(q0, r0 + aggregate_values(branches, p.agg_branch), p.combine, p.alpha);
  }

  struct Path {
    State state;           // s_d, the state the path ends in
    torch::Tensor action;  // a_d, the action it takes there
    double sigma;          // sum_{d'=1..d} lambda^d' (Q + r)
  };

  // Q_ts of one root action by the beam: enumerate every candidate path, prune to the top J.
  double beam_score(const State& s0, const torch::Tensor& a0, double q0, double r0) const {
    std::vector<Path> beam{{s0, a0, 0.0}};
    for (int64_t d = 1; d < p.depth; ++d) {
      const double discount = std::pow(p.lambda, static_cast<double>(d));
      std::vector<Path> candidates;
      for (const Path& path : beam) {
        for (const State& s_d : next(path.state, path.action)) {
          const auto a = actions(s_d, p.n);
          for (int64_t i = 0; i < p.n; ++i) {
            candidates.push_back(
                {s_d, a[i], path.sigma + discount * (q(s_d, a[i]) + r(s_d, a[i]))});
          }
        }
      }
      // Best first; NaN below everything; equal scores keep their enumeration order.
      auto key = [](const Path& c) {
        return std::isnan(c.sigma) ? -std::numeric_limits<double>::infinity() : c.sigma;
      };
      std::stable_sort(candidates.begin(), candidates.end(),
                       [&](const Path& x, const Path& y) { return key(x) > key(y); });
      candidates.resize(std::min<size_t>(candidates.size(), static_cast<size_t>(p.beam)));
      beam = std::move(candidates);
    }
    const double discount = std::pow(p.lambda, static_cast<double>(p.depth));
    std::vector<double> path_values;
    for (const Path& path : beam) {
      std::vector<double> branches;
      for (const State& s_leaf : next(path.state, path.action)) {
        const auto a = actions(s_leaf, p.n_leaf);
        std::vector<double> leaf_q;
        for (int64_t i = 0; i < p.n_leaf; ++i) leaf_q.push_back(q(s_leaf, a[i]));
        branches.push_back(aggregate_values(leaf_q, p.agg_leaf));
      }
      path_values.push_back(path.sigma + discount * aggregate_values(branches, p.agg_branch));
    }
    return combine_scalar(q0, r0 + aggregate_values(path_values, p.agg_node), p.combine, p.alpha);
  }
};

}  // namespace

ReferenceSearch::ReferenceSearch(const SearchParams& params, const SearchModels& models)
    : params_(params), models_(models) {
  params_.validate();
  models_.check();
}

SearchResult ReferenceSearch::search(const State& root, at::Generator& generator,
                                     const torch::Tensor& anchor) const {
  c10::InferenceMode inference;
  root.check(1);
  const int64_t batch = root.batch_size();
  if (batch == 0) throw std::invalid_argument("search: the root state batch is empty");
  if (params_.anchor != anchor.defined())
    throw std::invalid_argument("search: give an anchor action exactly when search.anchor is on");
  const Node node{params_, models_, generator};
  std::vector<torch::Tensor> candidates;
  std::vector<double> scores, plain_q, spreads;
  bool has_spread = true;
  for (int64_t b = 0; b < batch; ++b) {
    const State s0 = root.slice(b, b + 1);
    auto a0 = params_.anchor ? anchor.slice(0, b, b + 1) : node.actions(s0, params_.n);
    if (params_.anchor && params_.n > 1) a0 = torch::cat({a0, node.actions(s0, params_.n - 1)}, 0);
    candidates.push_back(a0);
    for (int64_t i = 0; i < params_.n; ++i) {
      const auto estimate = models_.critic->q_with_spread(s0, a0[i].unsqueeze(0));
      const double q0 = estimate.q.item<double>();
      has_spread = has_spread && estimate.spread.defined();
      spreads.push_back(estimate.spread.defined() ? estimate.spread.item<double>() : 0.0);
      plain_q.push_back(q0);
      if (params_.depth == 0) {
        scores.push_back(q0);
        continue;
      }
      const double r0 = node.r(s0, a0[i]);
      scores.push_back(params_.beam == 0 ? node.full_tree_score(s0, a0[i], q0, r0)
                                         : node.beam_score(s0, a0[i], q0, r0));
    }
  }
  SearchResult result;
  result.candidates = torch::stack(candidates);
  const auto options = torch::TensorOptions().dtype(torch::kDouble);
  result.scores = torch::tensor(scores, options).view({batch, params_.n});
  result.q = torch::tensor(plain_q, options).view({batch, params_.n});
  if (has_spread) result.spread = torch::tensor(spreads, options).view({batch, params_.n});
  result.index = select_root(result.scores, params_.select, generator, &result.all_nan);
  if (params_.anchor) result.index = gate_override(result.index, result.scores, result.spread, params_.margin);
  result.action = result.candidates.index({torch::arange(batch), result.index});
  return result;
}

}  // namespace qwm::search
