#include "models/dynamics_model.h"

#include <torch/torch.h>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"

namespace qwm::models {

void DynamicsModelOptions::validate() const {
  detail::require_positive(state_dim, "DynamicsModelOptions.state_dim");
  detail::require_positive(action_dim, "DynamicsModelOptions.action_dim");
  detail::require_positive_sizes(hidden_sizes, "DynamicsModelOptions.hidden_sizes");
  detail::require_positive(ensemble_size, "DynamicsModelOptions.ensemble_size");
  detail::require_less(log_std_min, log_std_max, "DynamicsModelOptions.log_std_min",
                       "DynamicsModelOptions.log_std_max");
  detail::require_finite(min_std, "DynamicsModelOptions.min_std");
  if (!(min_std > 0.0))
    throw std::invalid_argument("DynamicsModelOptions.min_std must be > 0, got " +
                                std::to_string(min_std));
}

void to_json(nlohmann::json& json, const DynamicsModelOptions& o) {
  json = {{"state_dim", o.state_dim},         {"action_dim", o.action_dim},
          {"hidden_sizes", o.hidden_sizes},   {"layer_norm", o.layer_norm},
          {"activation", o.activation},       {"ensemble_size", o.ensemble_size},
          {"gaussian", o.gaussian},           {"log_std_min", o.log_std_min},
          {"log_std_max", o.log_std_max},     {"min_std", o.min_std}};
}

void from_json(const nlohmann::json& json, DynamicsModelOptions& o) {
  const std::string what = "DynamicsModelOptions";
  detail::check_known_keys(json, {"state_dim", "action_dim", "hidden_sizes", "layer_norm",
                                  "activation", "ensemble_size", "gaussian", "log_std_min",
                                  "log_std_max", "min_std"}, what);
  detail::read_key(json, "state_dim", o.state_dim, what);
  detail::read_key(json, "action_dim", o.action_dim, what);
  detail::read_key(json, "hidden_sizes", o.hidden_sizes, what);
  detail::read_key(json, "layer_norm", o.layer_norm, what);
  detail::read_key(json, "activation", o.activation, what);
  detail::read_key(json, "ensemble_size", o.ensemble_size, what);
  detail::read_key(json, "gaussian", o.gaussian, what);
  detail::read_key(json, "log_std_min", o.log_std_min, what);
  detail::read_key(json, "log_std_max", o.log_std_max, what);
  detail::read_key(json, "min_std", o.min_std, what);
  o.validate();
}

DynamicsModelImpl::DynamicsModelImpl(DynamicsModelOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void DynamicsModelImpl::reset() {
  StackedMLPOptions net;
  net.ensemble_size = options_.ensemble_size;
  net.input_dim = options_.state_dim + options_.action_dim;
  net.hidden_sizes = options_.hidden_sizes;
  net.output_dim = (options_.gaussian ? 2 : 1) * options_.state_dim;
  net.layer_norm = options_.layer_norm;
  net.activation = options_.activation;
  network_ = register_module("network", StackedMLP(net));
  const int64_t S = options_.state_dim, A = options_.action_dim;
  s_mean_ = register_buffer("s_mean", torch::zeros({S}));
  s_std_ = register_buffer("s_std", torch::ones({S}));
  a_mean_ = register_buffer("a_mean", torch::zeros({A}));
  a_std_ = register_buffer("a_std", torch::ones({A}));
  delta_mean_ = register_buffer("delta_mean", torch::zeros({S}));
  delta_std_ = register_buffer("delta_std", torch::ones({S}));
}

void DynamicsModelImpl::set_normalization(const torch::Tensor& s_mean, const torch::Tensor& s_std,
                                          const torch::Tensor& a_mean, const torch::Tensor& a_std,
                                          const torch::Tensor& delta_mean,
                                          const torch::Tensor& delta_std) {
  auto assign = [&](torch::Tensor& buffer, const torch::Tensor& value, const char* name,
                    bool is_std) {
    detail::require(value.defined() && value.dim() == 1 && value.size(0) == buffer.size(0),
                    std::string("DynamicsModel::set_normalization: ") + name + " must be [" +
                        std::to_string(buffer.size(0)) + "], got " + detail::shape_string(value));
    detail::require(torch::isfinite(value).all().item<bool>(),
                    std::string("DynamicsModel::set_normalization: ") + name +
                        " has NaN or infinite entries");
    torch::NoGradGuard no_grad;
    const torch::Tensor converted = value.to(buffer.device(), buffer.scalar_type());
    buffer.copy_(is_std ? converted.abs().clamp_min(options_.min_std) : converted);
  };
  assign(s_mean_, s_mean, "s_mean", false);
  assign(s_std_, s_std, "s_std", true);
  assign(a_mean_, a_mean, "a_mean", false);
  assign(a_std_, a_std, "a_std", true);
  assign(delta_mean_, delta_mean, "delta_mean", false);
  assign(delta_std_, delta_std, "delta_std", true);
}

void DynamicsModelImpl::set_normalization_from_transitions(const torch::Tensor& s,
                                                           const torch::Tensor& a,
                                                           const torch::Tensor& s_next) {
  detail::require(s.dim() == 2 && a.dim() == 2 && s_next.sizes().equals(s.sizes()) &&
                      a.size(0) == s.size(0) && s.size(0) >= 2,
                  "DynamicsModel::set_normalization_from_transitions: expected s [N, S], a [N, A], "
                  "s_next [N, S] with N >= 2, got " + detail::shape_string(s) + ", " +
                      detail::shape_string(a) + ", " + detail::shape_string(s_next));
  torch::NoGradGuard no_grad;
  const torch::Tensor delta = s_next - s;
  set_normalization(s.mean(0), s.std(0, /*unbiased=*/false), a.mean(0), a.std(0, false),
                    delta.mean(0), delta.std(0, false));
}

std::pair<torch::Tensor, torch::Tensor> DynamicsModelImpl::heads(const torch::Tensor& s,
                                                                 const torch::Tensor& a) {
  detail::require_last_dim(s, options_.state_dim, "DynamicsModel state");
  detail::require_last_dim(a, options_.action_dim, "DynamicsModel action");
  detail::require(s.dim() == 2 && a.dim() == 2 && s.size(0) == a.size(0),
                  "DynamicsModel: expected s [B, S] and a [B, A], got " + detail::shape_string(s) +
                      " and " + detail::shape_string(a));
  const torch::Tensor input = torch::cat({(s - s_mean_) / s_std_, (a - a_mean_) / a_std_}, -1);
  const torch::Tensor out = network_->forward(input);   // [M, B, S] or [M, B, 2S]
  if (!options_.gaussian) return {out, torch::Tensor()};
  const auto chunks = out.chunk(2, -1);
  // Soft bounds (PETS): smooth, so the NLL keeps a gradient near the limits.
  torch::Tensor log_std = options_.log_std_max - torch::softplus(options_.log_std_max - chunks[1]);
  log_std = options_.log_std_min + torch::softplus(log_std - options_.log_std_min);
  return {chunks[0], log_std};
}

torch::Tensor DynamicsModelImpl::predict_members(const torch::Tensor& s, const torch::Tensor& a) {
  return s + heads(s, a).first * delta_std_ + delta_mean_;
}

torch::Tensor DynamicsModelImpl::predict(const torch::Tensor& s, const torch::Tensor& a) {
  return predict_members(s, a).mean(0);
}

torch::Tensor DynamicsModelImpl::sample(const torch::Tensor& s, const torch::Tensor& a, int64_t k,
                                        const OptionalGenerator& generator) {
  detail::require(k >= 1, "DynamicsModel::sample: k must be >= 1, got " + std::to_string(k));
  auto [mean, log_std] = heads(s, a);   // [M, B, S]
  const int64_t members = options_.ensemble_size;
  torch::Tensor delta;
  if (members == 1) {
    delta = mean.expand({k, mean.size(1), mean.size(2)});
    if (options_.gaussian) log_std = log_std.expand({k, mean.size(1), mean.size(2)});
  } else {
    const torch::Tensor member_of_sample =
        torch::arange(k, torch::TensorOptions().dtype(torch::kLong).device(mean.device()))
            .remainder(members);
    delta = mean.index_select(0, member_of_sample);
    if (options_.gaussian) log_std = log_std.index_select(0, member_of_sample);
  }
  if (options_.gaussian)
    delta = delta + torch::exp(log_std) * standard_normal(delta.sizes(), delta.options(), generator);
  return (s + delta * delta_std_ + delta_mean_).permute({1, 0, 2}).contiguous();   // [B, K, S]
}

torch::Tensor DynamicsModelImpl::loss(const torch::Tensor& s, const torch::Tensor& a,
                                      const torch::Tensor& s_next) {
  detail::require(s_next.defined() && s_next.sizes().equals(s.sizes()),
                  "DynamicsModel::loss: s_next must have the shape of s " + detail::shape_string(s) +
                      ", got " + detail::shape_string(s_next));
  const auto [mean, log_std] = heads(s, a);
  const torch::Tensor target = (s_next - s - delta_mean_) / delta_std_;   // [B, S], shared by members
  if (!options_.gaussian) return (mean - target).square().mean();
  // Gaussian negative log-likelihood without the constant 0.5 log(2 pi).
  return (0.5 * (mean - target).square() * torch::exp(-2.0 * log_std) + log_std).mean();
}

}  // namespace qwm::models
