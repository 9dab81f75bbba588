#include "search/mppi.h"

#include <c10/core/InferenceMode.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "models/random.h"

namespace qwm::search {

// Policy sequences: P H sampler rows and P (H - 1) world-model rows; each iteration: S H world-model
// rows, S sampler rows (the action at s_H) and S critic rows.
int64_t network_rows(const MppiParams& p) {
  return p.policy_samples * (2 * p.horizon - 1) + p.iterations * p.samples * (p.horizon + 2);
}

int64_t matched_samples(const MppiParams& p, int64_t tree_rows) {
  const int64_t left = tree_rows - p.policy_samples * (2 * p.horizon - 1);
  const int64_t samples = left / (p.iterations * (p.horizon + 2));
  if (samples <= p.policy_samples)
    throw std::invalid_argument(fmt::format(
        "search.mppi.samples = 0 matches the tree search's {} network rows per state, which leave {} sequences "
        "per iteration for policy_samples = {}, horizon = {}, iterations = {}: lower those or set samples",
        tree_rows, samples, p.policy_samples, p.horizon, p.iterations));
  return samples;
}

MppiPlanner::MppiPlanner(const MppiParams& params, const SearchModels& models, int64_t action_dim)
    : params_(params), models_(models), action_dim_(action_dim) {
  params_.validate();
  params_.elites = std::min(params_.elites, params_.samples);
  models_.check();
  if (action_dim < 1) throw std::invalid_argument(fmt::format("mppi: action_dim = {}: must be >= 1", action_dim));
}

State MppiPlanner::step(const State& states, const torch::Tensor& actions, at::Generator& generator) const {
  return models_.world_model->step(states, actions, 1, generator).flatten_batch(2);
}

torch::Tensor MppiPlanner::sample_one(const State& states, at::Generator& generator) const {
  auto actions = models_.sampler->sample(states, 1, generator);
  if (actions.dim() != 3 || actions.size(0) != states.batch_size() || actions.size(1) != 1 ||
      actions.size(2) != action_dim_)
    throw std::runtime_error(fmt::format("mppi: the action sampler returned [{}] for {} states; expected [{}, 1, {}]",
                                         fmt::join(actions.sizes(), ", "), states.batch_size(), states.batch_size(),
                                         action_dim_));
  return actions.squeeze(1);
}

torch::Tensor MppiPlanner::policy_sequences(const State& root, at::Generator& generator) const {
  const int64_t batch = root.batch_size(), p = params_.policy_samples, h = params_.horizon;
  State states = root.repeat_interleave(p);
  std::vector<torch::Tensor> steps;
  for (int64_t t = 0; t < h; ++t) {
    steps.push_back(sample_one(states, generator));
    if (t + 1 < h) states = step(states, steps.back(), generator);
  }
  return torch::stack(steps, 1).view({batch, p, h, action_dim_});
}

torch::Tensor MppiPlanner::sequence_values(const State& roots, const torch::Tensor& actions,
                                           at::Generator& generator) const {
  State states = roots;
  torch::Tensor value = torch::zeros({roots.batch_size()}, actions.options());
  double discount = 1;
  for (int64_t t = 0; t < params_.horizon; ++t) {
    const auto a = actions.select(1, t);
    if (models_.reward != nullptr) value = value + discount * models_.reward->reward(states, a);
    states = step(states, a, generator);
    discount *= params_.discount;
  }
  return value + discount * models_.critic->q(states, sample_one(states, generator));
}

SearchResult MppiPlanner::plan(const State& root, at::Generator& generator, const PlanContext& context) {
  c10::InferenceMode inference;
  root.check(1);
  const int64_t batch = root.batch_size();
  if (batch == 0) throw std::invalid_argument("mppi: the root state batch is empty");
  const bool remember = params_.warm_start && !context.episodes.empty();
  if (!context.episodes.empty() && static_cast<int64_t>(context.episodes.size()) != batch)
    throw std::invalid_argument(fmt::format("mppi: {} episode ids for {} root states", context.episodes.size(), batch));
  const int64_t h = params_.horizon, s = params_.samples, p = params_.policy_samples, e = params_.elites;
  const auto options = root[0].is_floating_point() ? root[0].options() : root[0].options().dtype(torch::kFloat32);

  torch::Tensor policy =
      p > 0 ? policy_sequences(root, generator).to(options) : torch::empty({batch, 0, h, action_dim_}, options);
  if (context.anchor.defined()) {
    if (p == 0) throw std::invalid_argument("mppi: search.anchor needs search.mppi.policy_samples >= 1");
    if (context.anchor.dim() != 2 || context.anchor.size(0) != batch || context.anchor.size(1) != action_dim_)
      throw std::invalid_argument(fmt::format("mppi: the anchor action must be [{}, {}]", batch, action_dim_));
    policy = policy.clone();
    policy.select(1, 0).select(1, 0).copy_(context.anchor);
  }

  auto mean = params_.centre_on_policy ? policy.select(1, 0).clone() : torch::zeros({batch, h, action_dim_}, options);
  if (remember && !params_.centre_on_policy) {
    for (int64_t b = 0; b < batch; ++b) {
      const auto previous = previous_mean_.find(context.episodes[b]);
      if (previous != previous_mean_.end() && h > 1) mean[b].narrow(0, 0, h - 1).copy_(previous->second.narrow(0, 1, h - 1));
    }
  }
  auto std = torch::full({batch, h, action_dim_}, params_.max_std, options);

  const State roots = root.repeat_interleave(s);
  const double neg_inf = -std::numeric_limits<double>::infinity();
  torch::Tensor elite_actions, elite_values, weights, no_value;
  for (int64_t i = 0; i < params_.iterations; ++i) {
    const auto noise = models::standard_normal({batch, s - p, h, action_dim_}, options, generator);
    const auto sampled = (mean.unsqueeze(1) + std.unsqueeze(1) * noise).clamp(-1, 1);
    const auto actions = torch::cat({policy, sampled}, 1);  // [B, S, H, A]
    auto values = sequence_values(roots, actions.flatten(0, 1), generator).view({batch, s});
    // NaN ranks below every number; a stable sort breaks ties by the lower index, so a row without
    // any value above -inf keeps sequences 0..E-1, the policy's first.
    values = torch::where(torch::isnan(values), torch::full_like(values, neg_inf), values);
    auto [sorted, order] = torch::sort(values, /*stable=*/true, /*dim=*/1, /*descending=*/true);
    elite_values = sorted.narrow(1, 0, e);
    const auto elite_index = order.narrow(1, 0, e);
    elite_actions = actions.gather(1, elite_index.view({batch, e, 1, 1}).expand({batch, e, h, action_dim_}));
    const auto best = elite_values.select(1, 0).unsqueeze(1);
    no_value = torch::isinf(best.squeeze(1)) & (best.squeeze(1) < 0);
    weights = torch::exp(params_.temperature * (elite_values - best));
    // A row without any value follows its first elite alone.
    auto first_only = torch::zeros_like(weights);
    first_only.select(1, 0).fill_(1);
    weights = torch::where(no_value.unsqueeze(1), first_only, weights);
    weights = weights / weights.sum(1, true);
    const auto w = weights.view({batch, e, 1, 1});
    mean = (w * elite_actions).sum(1);
    std = (w * (elite_actions - mean.unsqueeze(1)).square()).sum(1).sqrt().clamp(params_.min_std, params_.max_std);
  }

  SearchResult result;
  result.index = torch::multinomial(weights, 1, /*replacement=*/false, generator).squeeze(1);
  result.candidates = elite_actions.select(2, 0);  // [B, E, A]
  result.scores = elite_values;
  result.all_nan = no_value;
  auto action = result.candidates.gather(1, result.index.view({batch, 1, 1}).expand({batch, 1, action_dim_})).squeeze(1);
  if (context.explore)
    action = action + std.select(1, 0) * models::standard_normal({batch, action_dim_}, options, generator);
  result.action = action.clamp(-1, 1);
  last_mean_ = mean;
  if (remember) {
    std::map<int64_t, torch::Tensor> kept;
    for (int64_t b = 0; b < batch; ++b) kept[context.episodes[b]] = mean[b].clone();
    previous_mean_ = std::move(kept);
  }
  return result;
}

}  // namespace qwm::search
