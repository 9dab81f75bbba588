#include "models/critic_ensemble.h"

#include <torch/torch.h>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"

namespace qwm::models {

void CriticEnsembleOptions::validate() const {
  detail::require_positive(state_dim, "CriticEnsembleOptions.state_dim");
  detail::require_positive(action_dim, "CriticEnsembleOptions.action_dim");
  detail::require_positive(ensemble_size, "CriticEnsembleOptions.ensemble_size");
  detail::require_positive_sizes(hidden_sizes, "CriticEnsembleOptions.hidden_sizes");
}

StackedMLPOptions CriticEnsembleOptions::stacked_options() const {
  StackedMLPOptions o;
  o.ensemble_size = ensemble_size;
  o.input_dim = state_dim + action_dim;
  o.hidden_sizes = hidden_sizes;
  o.output_dim = 1;
  o.layer_norm = layer_norm;
  o.activation = activation;
  return o;
}

void to_json(nlohmann::json& json, const CriticEnsembleOptions& o) {
  json = {{"state_dim", o.state_dim},       {"action_dim", o.action_dim},
          {"ensemble_size", o.ensemble_size}, {"hidden_sizes", o.hidden_sizes},
          {"layer_norm", o.layer_norm},     {"activation", o.activation}};
}

void from_json(const nlohmann::json& json, CriticEnsembleOptions& o) {
  const std::string what = "CriticEnsembleOptions";
  detail::check_known_keys(json, {"state_dim", "action_dim", "ensemble_size", "hidden_sizes",
                                  "layer_norm", "activation"}, what);
  detail::read_key(json, "state_dim", o.state_dim, what);
  detail::read_key(json, "action_dim", o.action_dim, what);
  detail::read_key(json, "ensemble_size", o.ensemble_size, what);
  detail::read_key(json, "hidden_sizes", o.hidden_sizes, what);
  detail::read_key(json, "layer_norm", o.layer_norm, what);
  detail::read_key(json, "activation", o.activation, what);
  o.validate();
}

CriticEnsembleImpl::CriticEnsembleImpl(CriticEnsembleOptions options)
    : options_(std::move(options)) {
  options_.validate();
  reset();
}

void CriticEnsembleImpl::reset() {
  network_ = register_module("network", StackedMLP(options_.stacked_options()));
}

torch::Tensor CriticEnsembleImpl::joined_input(const torch::Tensor& s, const torch::Tensor& a) const {
  detail::require_last_dim(s, options_.state_dim, "CriticEnsemble state");
  detail::require_last_dim(a, options_.action_dim, "CriticEnsemble action");
  detail::require((s.dim() == 2 || s.dim() == 3) && (a.dim() == 2 || a.dim() == 3),
                  "CriticEnsemble: expected s [B, S] or [E, B, S] and a [B, A] or [E, B, A], got " +
                      detail::shape_string(s) + " and " + detail::shape_string(a));
  if (s.dim() == a.dim()) {
    detail::require(s.sizes().slice(0, s.dim() - 1).equals(a.sizes().slice(0, a.dim() - 1)),
                    "CriticEnsemble: state and action batch shapes differ: " +
                        detail::shape_string(s) + " vs " + detail::shape_string(a));
    return torch::cat({s, a}, -1);
  }
  // One of them is shared across members: broadcast it to [E, B, *].
  const torch::Tensor& stacked = s.dim() == 3 ? s : a;
  const int64_t members = stacked.size(0), batch = stacked.size(1);
  const torch::Tensor s3 = s.dim() == 3 ? s : s.unsqueeze(0).expand({members, batch, s.size(-1)});
  const torch::Tensor a3 = a.dim() == 3 ? a : a.unsqueeze(0).expand({members, batch, a.size(-1)});
  return torch::cat({s3, a3}, -1);
}

torch::Tensor CriticEnsembleImpl::forward(const torch::Tensor& s, const torch::Tensor& a) {
  return network_->forward(joined_input(s, a)).squeeze(-1);
}

torch::Tensor CriticEnsembleImpl::forward_members(const torch::Tensor& s, const torch::Tensor& a,
                                                  const torch::Tensor& members) {
  return network_->forward_members(joined_input(s, a), members).squeeze(-1);
}

torch::Tensor CriticEnsembleImpl::mean(const torch::Tensor& s, const torch::Tensor& a) {
  return forward(s, a).mean(0);
}

torch::Tensor CriticEnsembleImpl::min_of_random_subset(const torch::Tensor& s, const torch::Tensor& a,
                                                       int64_t k,
                                                       const OptionalGenerator& generator) {
  detail::require(k >= 1 && k <= options_.ensemble_size,
                  "CriticEnsemble::min_of_random_subset: k must be in [1, " +
                      std::to_string(options_.ensemble_size) + "], got " + std::to_string(k));
  const torch::Tensor members = random_subset(options_.ensemble_size, k, s.device(), generator);
  detail::require(s.dim() == 2 && a.dim() == 2,
                  "CriticEnsemble::min_of_random_subset: expected s [B, S] and a [B, A]");
  return std::get<0>(forward_members(s, a, members).min(0));
}

CriticEnsemble CriticEnsembleImpl::clone_target() const {
  CriticEnsemble target(std::dynamic_pointer_cast<CriticEnsembleImpl>(clone()));
  set_requires_grad(*target, false);
  return target;
}

MLP CriticEnsembleImpl::member(int64_t e) const { return network_->member(e); }

void CriticEnsembleImpl::set_member(int64_t e, const MLP& mlp) { network_->set_member(e, mlp); }

}  // namespace qwm::models
