#include "models/flow_policy.h"

#include <torch/torch.h>

#include <cmath>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"

namespace qwm::models {

void FlowPolicyOptions::validate() const {
  detail::require_positive(state_dim, "FlowPolicyOptions.state_dim");
  detail::require_positive(action_dim, "FlowPolicyOptions.action_dim");
  detail::require_positive(time_embedding_dim, "FlowPolicyOptions.time_embedding_dim");
  if (time_embedding_dim % 2 != 0)
    throw std::invalid_argument("FlowPolicyOptions.time_embedding_dim must be even, got " +
                                std::to_string(time_embedding_dim));
  detail::require_finite(fourier_init_std, "FlowPolicyOptions.fourier_init_std");
  if (!(fourier_init_std > 0.0))
    throw std::invalid_argument("FlowPolicyOptions.fourier_init_std must be > 0");
  if (blocks < 0)
    throw std::invalid_argument("FlowPolicyOptions.blocks must be >= 0, got " +
                                std::to_string(blocks));
  detail::require_positive(width, "FlowPolicyOptions.width");
  detail::require_positive(block_expansion, "FlowPolicyOptions.block_expansion");
  detail::require_positive(sampling_steps, "FlowPolicyOptions.sampling_steps");
  detail::require_finite(action_clip, "FlowPolicyOptions.action_clip");
  if (!(action_clip > 0.0))
    throw std::invalid_argument("FlowPolicyOptions.action_clip must be > 0, got " +
                                std::to_string(action_clip));
}

void to_json(nlohmann::json& json, const FlowPolicyOptions& o) {
  json = {{"state_dim", o.state_dim},
          {"action_dim", o.action_dim},
          {"time_embedding_dim", o.time_embedding_dim},
          {"fourier_init_std", o.fourier_init_std},
          {"blocks", o.blocks},
          {"width", o.width},
          {"block_expansion", o.block_expansion},
          {"layer_norm", o.layer_norm},
          {"activation", o.activation},
          {"sampling_steps", o.sampling_steps},
          {"action_clip", o.action_clip},
          {"clip_each_step", o.clip_each_step}};
}

void from_json(const nlohmann::json& json, FlowPolicyOptions& o) {
  const std::string what = "FlowPolicyOptions";
  detail::check_known_keys(json, {"state_dim", "action_dim", "time_embedding_dim",
                                  "fourier_init_std", "blocks", "width", "block_expansion",
                                  "layer_norm", "activation", "sampling_steps", "action_clip",
                                  "clip_each_step"},
                           what);
  detail::read_key(json, "state_dim", o.state_dim, what);
  detail::read_key(json, "action_dim", o.action_dim, what);
  detail::read_key(json, "time_embedding_dim", o.time_embedding_dim, what);
  detail::read_key(json, "fourier_init_std", o.fourier_init_std, what);
  detail::read_key(json, "blocks", o.blocks, what);
  detail::read_key(json, "width", o.width, what);
  detail::read_key(json, "block_expansion", o.block_expansion, what);
  detail::read_key(json, "layer_norm", o.layer_norm, what);
  detail::read_key(json, "activation", o.activation, what);
  detail::read_key(json, "sampling_steps", o.sampling_steps, what);
  detail::read_key(json, "action_clip", o.action_clip, what);
  detail::read_key(json, "clip_each_step", o.clip_each_step, what);
  o.validate();
}

FlowPolicyImpl::FlowPolicyImpl(FlowPolicyOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void FlowPolicyImpl::reset() {
  const int64_t t_dim = options_.time_embedding_dim;
  fourier_frequencies_ = register_parameter(
      "fourier_frequencies", torch::randn({t_dim / 2}) * options_.fourier_init_std);
  MLPOptions time;
  time.input_dim = t_dim;
  time.hidden_sizes = {2 * t_dim};
  time.output_dim = t_dim;
  time.activation = Activation::SiLU;
  time_mlp_ = register_module("time_mlp", MLP(time));
  input_ = register_module(
      "input", torch::nn::Linear(options_.state_dim + options_.action_dim + t_dim, options_.width));
  block_norms_.clear();
  block_in_.clear();
  block_out_.clear();
  const int64_t inner = options_.width * options_.block_expansion;
  for (int64_t b = 0; b < options_.blocks; ++b) {
    const std::string suffix = std::to_string(b);
    if (options_.layer_norm)
      block_norms_.push_back(register_module(
          "block_norm" + suffix, torch::nn::LayerNorm(torch::nn::LayerNormOptions({options_.width}))));
    block_in_.push_back(
        register_module("block_in" + suffix, torch::nn::Linear(options_.width, inner)));
    block_out_.push_back(
        register_module("block_out" + suffix, torch::nn::Linear(inner, options_.width)));
  }
  output_ = register_module("output", torch::nn::Linear(options_.width, options_.action_dim));
}

torch::Tensor FlowPolicyImpl::time_embedding(const torch::Tensor& t) {
  const torch::Tensor phase = 2.0 * M_PI * t.reshape({-1, 1}) * fourier_frequencies_.unsqueeze(0);
  return time_mlp_->forward(torch::cat({torch::cos(phase), torch::sin(phase)}, -1));
}

torch::Tensor FlowPolicyImpl::residual_trunk(torch::Tensor h) {
  for (size_t b = 0; b < block_in_.size(); ++b) {
    torch::Tensor branch = options_.layer_norm ? block_norms_[b]->forward(h) : h;
    branch = block_out_[b]->forward(
        apply_activation(block_in_[b]->forward(branch), options_.activation));
    h = h + branch;
  }
  return output_->forward(apply_activation(h, options_.activation));
}

torch::Tensor FlowPolicyImpl::velocity(const torch::Tensor& s, const torch::Tensor& x_t,
                                       const torch::Tensor& t) {
  detail::require_last_dim(s, options_.state_dim, "FlowPolicy state");
  detail::require_last_dim(x_t, options_.action_dim, "FlowPolicy x_t");
  detail::require(s.dim() == 2 && x_t.dim() == 2 && s.size(0) == x_t.size(0) &&
                      t.numel() == s.size(0),
                  "FlowPolicy::velocity: expected s [N, S], x_t [N, A], t [N], got " +
                      detail::shape_string(s) + ", " + detail::shape_string(x_t) + ", " +
                      detail::shape_string(t));
  const torch::Tensor h = input_->forward(torch::cat({s, x_t, time_embedding(t)}, -1));
  return residual_trunk(h);
}

torch::Tensor FlowPolicyImpl::bc_loss(const torch::Tensor& s, const torch::Tensor& a,
                                      const OptionalGenerator& generator, const torch::Tensor& weights) {
  detail::require(a.dim() == 2 && s.dim() == 2 && a.size(0) == s.size(0),
                  "FlowPolicy::bc_loss: expected s [B, S] and a [B, A], got " +
                      detail::shape_string(s) + " and " + detail::shape_string(a));
  const torch::Tensor x0 = standard_normal(a.sizes(), a.options(), generator);
  const torch::Tensor t = standard_uniform({a.size(0), 1}, a.options(), generator);
  const torch::Tensor x_t = (1.0 - t) * x0 + t * a;
  if (!weights.defined()) return torch::mse_loss(velocity(s, x_t, t), a - x0);
  detail::require(weights.dim() == 1 && weights.size(0) == a.size(0),
                  "FlowPolicy::bc_loss: expected weights [B], got " + detail::shape_string(weights));
  return ((velocity(s, x_t, t) - (a - x0)).pow(2).mean(1) * weights.detach()).mean();
}

torch::Tensor FlowPolicyImpl::sample(const torch::Tensor& s, int64_t n,
                                     const OptionalGenerator& generator) {
  detail::require(s.defined() && s.dim() == 2,
                  "FlowPolicy::sample: expected s [B, S], got " + detail::shape_string(s));
  detail::require(n >= 1, "FlowPolicy::sample: n must be >= 1, got " + std::to_string(n));
  return sample_from_noise(
      s, standard_normal({s.size(0), n, options_.action_dim}, s.options(), generator));
}

torch::Tensor FlowPolicyImpl::sample_from_noise(const torch::Tensor& s, const torch::Tensor& noise) {
  detail::require_last_dim(s, options_.state_dim, "FlowPolicy state");
  detail::require(s.dim() == 2 && noise.dim() == 3 && noise.size(0) == s.size(0) &&
                      noise.size(2) == options_.action_dim,
                  "FlowPolicy::sample_from_noise: expected s [B, S] and noise [B, n, " +
                      std::to_string(options_.action_dim) + "], got " + detail::shape_string(s) +
                      " and " + detail::shape_string(noise));
  const int64_t batch = s.size(0), n = noise.size(1);
  const int64_t S = options_.state_dim, A = options_.action_dim;
  // Split the input layer so that the state part is projected once, not once per Euler step, and
  // the time part once per step for all rows (every row shares t).
  const torch::Tensor weight = input_->weight;   // [width, S + A + T]
  const torch::Tensor w_state = weight.narrow(1, 0, S);
  const torch::Tensor w_action = weight.narrow(1, S, A);
  const torch::Tensor w_time = weight.narrow(1, S + A, options_.time_embedding_dim);
  const torch::Tensor state_part =
      torch::addmm(input_->bias, s, w_state.t()).unsqueeze(1).expand({batch, n, options_.width})
          .reshape({batch * n, options_.width});
  torch::Tensor x = noise.reshape({batch * n, A});
  const double dt = 1.0 / static_cast<double>(options_.sampling_steps);
  for (int64_t step = 0; step < options_.sampling_steps; ++step) {
    const torch::Tensor t = torch::full({1}, step * dt, s.options());
    const torch::Tensor time_part = torch::mm(time_embedding(t), w_time.t());   // [1, width]
    const torch::Tensor h = torch::addmm(state_part + time_part, x, w_action.t());
    x = x + dt * residual_trunk(h);
    if (options_.clip_each_step) x = x.clamp(-options_.action_clip, options_.action_clip);
  }
  return x.clamp(-options_.action_clip, options_.action_clip).reshape({batch, n, A});
}

FlowPolicy FlowPolicyImpl::clone_ema() const {
  FlowPolicy ema(std::dynamic_pointer_cast<FlowPolicyImpl>(clone()));
  set_requires_grad(*ema, false);
  return ema;
}

void ema_update(FlowPolicy& ema, const FlowPolicy& online, double rate) {
  polyak_update(*ema, *online, rate);
}

}  // namespace qwm::models
