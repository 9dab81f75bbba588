#include "models/edit_policy.h"

#include <torch/torch.h>

#include <cmath>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"
#include "models/gaussian_actor.h"

namespace qwm::models {

void EditPolicyOptions::validate() const {
  detail::require_positive(state_dim, "EditPolicyOptions.state_dim");
  detail::require_positive(action_dim, "EditPolicyOptions.action_dim");
  detail::require_positive_sizes(hidden_sizes, "EditPolicyOptions.hidden_sizes");
  detail::require_finite(beta, "EditPolicyOptions.beta");
  if (!(beta > 0.0 && beta <= 2.0))
    throw std::invalid_argument("EditPolicyOptions.beta must be in (0, 2], got " +
                                std::to_string(beta));
  detail::require_less(log_std_min, log_std_max, "EditPolicyOptions.log_std_min",
                       "EditPolicyOptions.log_std_max");
}

void to_json(nlohmann::json& json, const EditPolicyOptions& o) {
  json = {{"state_dim", o.state_dim},       {"action_dim", o.action_dim},
          {"hidden_sizes", o.hidden_sizes}, {"layer_norm", o.layer_norm},
          {"activation", o.activation},     {"beta", o.beta},
          {"log_std_min", o.log_std_min},   {"log_std_max", o.log_std_max},
          {"clip_to_bounds", o.clip_to_bounds}};
}

void from_json(const nlohmann::json& json, EditPolicyOptions& o) {
  const std::string what = "EditPolicyOptions";
  detail::check_known_keys(json, {"state_dim", "action_dim", "hidden_sizes", "layer_norm",
                                  "activation", "beta", "log_std_min", "log_std_max",
                                  "clip_to_bounds"}, what);
  detail::read_key(json, "state_dim", o.state_dim, what);
  detail::read_key(json, "action_dim", o.action_dim, what);
  detail::read_key(json, "hidden_sizes", o.hidden_sizes, what);
  detail::read_key(json, "layer_norm", o.layer_norm, what);
  detail::read_key(json, "activation", o.activation, what);
  detail::read_key(json, "beta", o.beta, what);
  detail::read_key(json, "log_std_min", o.log_std_min, what);
  detail::read_key(json, "log_std_max", o.log_std_max, what);
  detail::read_key(json, "clip_to_bounds", o.clip_to_bounds, what);
  o.validate();
}

EditPolicyImpl::EditPolicyImpl(EditPolicyOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void EditPolicyImpl::reset() {
  MLPOptions trunk;
  trunk.input_dim = options_.state_dim + options_.action_dim;
  trunk.hidden_sizes = options_.hidden_sizes;
  trunk.output_dim = 2 * options_.action_dim;
  trunk.layer_norm = options_.layer_norm;
  trunk.activation = options_.activation;
  trunk_ = register_module("trunk", MLP(trunk));
}

std::pair<torch::Tensor, torch::Tensor> EditPolicyImpl::forward(const torch::Tensor& s,
                                                                const torch::Tensor& a_base) {
  detail::require_last_dim(s, options_.state_dim, "EditPolicy state");
  detail::require_last_dim(a_base, options_.action_dim, "EditPolicy base action");
  detail::require(s.dim() == 2 && (a_base.dim() == 2 || a_base.dim() == 3) &&
                      a_base.size(0) == s.size(0),
                  "EditPolicy: expected s [B, S] and a_base [B, A] or [B, n, A], got " +
                      detail::shape_string(s) + " and " + detail::shape_string(a_base));
  torch::Tensor state = s;
  if (a_base.dim() == 3) state = s.unsqueeze(1).expand({s.size(0), a_base.size(1), s.size(1)});
  const auto chunks = trunk_->forward(torch::cat({state, a_base}, -1)).chunk(2, -1);
  return {chunks[0], chunks[1].clamp(options_.log_std_min, options_.log_std_max)};
}

EditSample EditPolicyImpl::edit(const torch::Tensor& s, const torch::Tensor& a_base,
                                const OptionalGenerator& generator) {
  const auto [mean, log_std] = forward(s, a_base);
  const torch::Tensor noise = standard_normal(mean.sizes(), mean.options(), generator);
  const torch::Tensor u = mean + torch::exp(log_std) * noise;   // reparameterised
  torch::Tensor edited = a_base + options_.beta * torch::tanh(u);
  if (options_.clip_to_bounds) edited = edited.clamp(-1.0, 1.0);
  // The beta scaling is part of the change of variables: log|d edited/du| = log beta + log(1-tanh^2).
  const double log_beta = std::log(options_.beta) * static_cast<double>(options_.action_dim);
  return {edited, tanh_gaussian_log_prob(u, mean, log_std) - log_beta};
}

torch::Tensor EditPolicyImpl::deterministic_edit(const torch::Tensor& s, const torch::Tensor& a_base) {
  torch::Tensor edited = a_base + options_.beta * torch::tanh(forward(s, a_base).first);
  return options_.clip_to_bounds ? edited.clamp(-1.0, 1.0) : edited;
}

torch::Tensor EditPolicyImpl::log_prob(const torch::Tensor& s, const torch::Tensor& a_base,
                                       const torch::Tensor& edited) {
  detail::require(edited.defined() && edited.sizes().equals(a_base.sizes()),
                  "EditPolicy::log_prob: edited must have a_base's shape " +
                      detail::shape_string(a_base) + ", got " + detail::shape_string(edited));
  const auto [mean, log_std] = forward(s, a_base);
  const double bound = 1.0 - 1e-6;
  const torch::Tensor u = torch::atanh(((edited - a_base) / options_.beta).clamp(-bound, bound));
  const double log_beta = std::log(options_.beta) * static_cast<double>(options_.action_dim);
  return tanh_gaussian_log_prob(u, mean, log_std) - log_beta;
}

}  // namespace qwm::models
