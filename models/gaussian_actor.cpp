#include "models/gaussian_actor.h"

#include <torch/torch.h>

#include <cmath>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"

namespace qwm::models {

void GaussianActorOptions::validate() const {
  detail::require_positive(state_dim, "GaussianActorOptions.state_dim");
  detail::require_positive(action_dim, "GaussianActorOptions.action_dim");
  detail::require_positive_sizes(hidden_sizes, "GaussianActorOptions.hidden_sizes");
  detail::require_less(log_std_min, log_std_max, "GaussianActorOptions.log_std_min",
                       "GaussianActorOptions.log_std_max");
}

void to_json(nlohmann::json& json, const GaussianActorOptions& o) {
  json = {{"state_dim", o.state_dim},     {"action_dim", o.action_dim},
          {"hidden_sizes", o.hidden_sizes}, {"layer_norm", o.layer_norm},
          {"activation", o.activation},   {"log_std_min", o.log_std_min},
          {"log_std_max", o.log_std_max}};
}

void from_json(const nlohmann::json& json, GaussianActorOptions& o) {
  const std::string what = "GaussianActorOptions";
  detail::check_known_keys(json, {"state_dim", "action_dim", "hidden_sizes", "layer_norm",
                                  "activation", "log_std_min", "log_std_max"}, what);
  detail::read_key(json, "state_dim", o.state_dim, what);
  detail::read_key(json, "action_dim", o.action_dim, what);
  detail::read_key(json, "hidden_sizes", o.hidden_sizes, what);
  detail::read_key(json, "layer_norm", o.layer_norm, what);
  detail::read_key(json, "activation", o.activation, what);
  detail::read_key(json, "log_std_min", o.log_std_min, what);
  detail::read_key(json, "log_std_max", o.log_std_max, what);
  o.validate();
}

torch::Tensor log_tanh_jacobian(const torch::Tensor& u) {
  return 2.0 * (std::log(2.0) - u - torch::softplus(-2.0 * u));
}

torch::Tensor tanh_gaussian_log_prob(const torch::Tensor& u, const torch::Tensor& mean,
                                     const torch::Tensor& log_std) {
  const torch::Tensor z = (u - mean) * torch::exp(-log_std);
  const double half_log_two_pi = 0.5 * std::log(2.0 * M_PI);
  const torch::Tensor gaussian = -0.5 * z.square() - log_std - half_log_two_pi;
  return (gaussian - log_tanh_jacobian(u)).sum(-1);
}

GaussianActorImpl::GaussianActorImpl(GaussianActorOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void GaussianActorImpl::reset() {
  MLPOptions trunk;
  trunk.input_dim = options_.state_dim;
  trunk.hidden_sizes = options_.hidden_sizes;
  trunk.output_dim = 2 * options_.action_dim;
  trunk.layer_norm = options_.layer_norm;
  trunk.activation = options_.activation;
  trunk_ = register_module("trunk", MLP(trunk));
}

GaussianParams GaussianActorImpl::forward(const torch::Tensor& s) {
  detail::require_last_dim(s, options_.state_dim, "GaussianActor state");
  const auto chunks = trunk_->forward(s).chunk(2, -1);
  return {chunks[0], chunks[1].clamp(options_.log_std_min, options_.log_std_max)};
}

ActionSample GaussianActorImpl::sample(const torch::Tensor& s, int64_t n,
                                       const OptionalGenerator& generator) {
  detail::require(s.defined() && s.dim() == 2, "GaussianActor::sample: expected s [B, S], got " +
                                                   detail::shape_string(s));
  detail::require(n >= 1, "GaussianActor::sample: n must be >= 1, got " + std::to_string(n));
  const GaussianParams params = forward(s);
  const torch::Tensor mean = params.mean.unsqueeze(1);         // [B, 1, A]
  const torch::Tensor log_std = params.log_std.unsqueeze(1);
  const torch::Tensor noise =
      standard_normal({s.size(0), n, options_.action_dim}, params.mean.options(), generator);
  const torch::Tensor u = mean + torch::exp(log_std) * noise;  // reparameterised
  return {torch::tanh(u), tanh_gaussian_log_prob(u, mean, log_std)};
}

torch::Tensor GaussianActorImpl::log_prob(const torch::Tensor& s, const torch::Tensor& a) {
  detail::require_last_dim(a, options_.action_dim, "GaussianActor::log_prob action");
  detail::require(s.dim() == 2 && (a.dim() == 2 || a.dim() == 3) && a.size(0) == s.size(0),
                  "GaussianActor::log_prob: expected s [B, S] and a [B, A] or [B, n, A], got " +
                      detail::shape_string(s) + " and " + detail::shape_string(a));
  GaussianParams params = forward(s);
  if (a.dim() == 3) {
    params.mean = params.mean.unsqueeze(1);
    params.log_std = params.log_std.unsqueeze(1);
  }
  const double bound = 1.0 - 1e-6;
  const torch::Tensor u = torch::atanh(a.clamp(-bound, bound));
  return tanh_gaussian_log_prob(u, params.mean, params.log_std);
}

torch::Tensor GaussianActorImpl::mode(const torch::Tensor& s) { return torch::tanh(forward(s).mean); }

}  // namespace qwm::models
