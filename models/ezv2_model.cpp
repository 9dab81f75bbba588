#include "models/ezv2_model.h"

#include <torch/torch.h>

#include "models/detail/validate.h"
#include "models/gaussian_actor.h"

namespace qwm::models {

void EzV2ModelOptions::validate() const {
  const std::string what = "EzV2ModelOptions.";
  detail::require_positive(state_dim, what + "state_dim");
  detail::require_positive(action_dim, what + "action_dim");
  detail::require_positive(latent_dim, what + "latent_dim");
  detail::require_positive(block_dim, what + "block_dim");
  detail::require_positive(blocks, what + "blocks");
  detail::require_positive(action_embed_dim, what + "action_embed_dim");
  detail::require_positive(head_dim, what + "head_dim");
  detail::require_positive(projection_dim, what + "projection_dim");
  detail::require_finite(min_std, what + "min_std");
  if (min_std <= 0) throw std::invalid_argument(what + "min_std must be > 0, got " + std::to_string(min_std));
  two_hot.validate();
}

EzV2ResidualBlockImpl::EzV2ResidualBlockImpl(int64_t dim, int64_t hidden) : dim_(dim), hidden_(hidden) { reset(); }

void EzV2ResidualBlockImpl::reset() {
  norm_ = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim_})));
  expand_ = register_module("expand", torch::nn::Linear(dim_, hidden_));
  contract_ = register_module("contract", torch::nn::Linear(hidden_, dim_));
}

torch::Tensor EzV2ResidualBlockImpl::forward(const torch::Tensor& x) {
  return x + contract_->forward(torch::relu(expand_->forward(norm_->forward(x))));
}

namespace {

MLP make_mlp(int64_t in, std::vector<int64_t> hidden, int64_t out) {
  MLPOptions o;
  o.input_dim = in;
  o.hidden_sizes = std::move(hidden);
  o.output_dim = out;
  o.layer_norm = true;
  return MLP(o);
}

torch::nn::LayerNorm layer_norm(int64_t dim) { return torch::nn::LayerNorm(torch::nn::LayerNormOptions({dim})); }

constexpr double kActionClip = 0.999;  // EZ-V2 clips every action it scores to +-0.999 (atanh stays finite)

}  // namespace

torch::Tensor EzV2Policy::sample(int64_t n, at::Generator& generator) const {
  const auto m = mean.unsqueeze(-2), s = std.unsqueeze(-2);
  auto shape = m.sizes().vec();
  shape[shape.size() - 2] = n;
  return torch::tanh(m + s * torch::randn(shape, generator, mean.options()));
}

torch::Tensor EzV2Policy::log_prob(const torch::Tensor& actions) const {
  const auto u = torch::atanh(actions.clamp(-kActionClip, kActionClip));
  return tanh_gaussian_log_prob(u, mean.unsqueeze(-2), std.log().unsqueeze(-2));
}

EzV2ModelImpl::EzV2ModelImpl(EzV2ModelOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void EzV2ModelImpl::reset() {
  const auto& o = options_;
  const int64_t L = o.latent_dim, bins = o.two_hot.bins;
  represent_in_ = register_module("represent_in", torch::nn::Linear(o.state_dim, L));
  represent_norm_ = register_module("represent_norm", layer_norm(L));
  represent_blocks_ = register_module("represent_blocks", torch::nn::ModuleList());
  dynamics_blocks_ = register_module("dynamics_blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.blocks; ++i) {
    represent_blocks_->push_back(EzV2ResidualBlock(L, o.block_dim));
    dynamics_blocks_->push_back(EzV2ResidualBlock(L, o.block_dim));
  }
  action_in_ = register_module("action_in", torch::nn::Linear(o.action_dim, o.action_embed_dim));
  action_norm_ = register_module("action_norm", layer_norm(o.action_embed_dim));
  dynamics_norm_ = register_module("dynamics_norm", layer_norm(L + o.action_embed_dim));
  dynamics_in_ = register_module("dynamics_in", torch::nn::Linear(L + o.action_embed_dim, o.block_dim));
  dynamics_out_ = register_module("dynamics_out", torch::nn::Linear(o.block_dim, L));
  const std::vector<int64_t> head_hidden{o.head_dim, o.head_dim};
  reward_block_ = register_module("reward_block", EzV2ResidualBlock(L, L));
  reward_norm_ = register_module("reward_norm", layer_norm(L));
  reward_ = register_module("reward", make_mlp(L, head_hidden, bins));
  value_block_ = register_module("value_block", EzV2ResidualBlock(L, L));
  value_norm_ = register_module("value_norm", layer_norm(L));
  value_ = register_module("value", make_mlp(L, head_hidden, bins));
  policy_block_ = register_module("policy_block", EzV2ResidualBlock(L, L));
  policy_norm_ = register_module("policy_norm", layer_norm(L));
  policy_ = register_module("policy", make_mlp(L, head_hidden, 2 * o.action_dim));
  projection_ = register_module("projection", make_mlp(L, {o.projection_dim, o.projection_dim}, L));
  projection_norm_ = register_module("projection_norm", layer_norm(L));
  prediction_ = register_module("prediction", make_mlp(L, {o.projection_dim}, L));
  torch::NoGradGuard no_grad;
  for (auto* head : {&reward_, &policy_}) {
    auto last = (*head)->linears().back();
    last->weight.zero_();
    last->bias.zero_();
  }
}

torch::Tensor EzV2ModelImpl::blocks(torch::nn::ModuleList& list, torch::Tensor x) {
  for (const auto& block : *list) x = block->as<EzV2ResidualBlockImpl>()->forward(x);
  return x;
}

torch::Tensor EzV2ModelImpl::represent(const torch::Tensor& obs) {
  return blocks(represent_blocks_, torch::tanh(represent_norm_->forward(represent_in_->forward(obs))));
}

torch::Tensor EzV2ModelImpl::next(const torch::Tensor& z, const torch::Tensor& a) {
  const auto embedded = torch::relu(action_norm_->forward(action_in_->forward(a.to(z.dtype()))));
  const auto hidden = torch::relu(dynamics_in_->forward(dynamics_norm_->forward(torch::cat({z, embedded}, -1))));
  return blocks(dynamics_blocks_, z + dynamics_out_->forward(hidden));
}

torch::Tensor EzV2ModelImpl::reward_logits(const torch::Tensor& next_z) {
  return reward_->forward(reward_norm_->forward(reward_block_->forward(next_z)));
}

torch::Tensor EzV2ModelImpl::value_logits(const torch::Tensor& z) {
  return value_->forward(value_norm_->forward(value_block_->forward(z)));
}

EzV2Policy EzV2ModelImpl::policy(const torch::Tensor& z) {
  const auto out = policy_->forward(policy_norm_->forward(policy_block_->forward(z))).chunk(2, -1);
  return {5.0 * torch::tanh(out[0] / 5.0), torch::nn::functional::softplus(out[1] + 1.0) + options_.min_std};
}

torch::Tensor EzV2ModelImpl::project(const torch::Tensor& z) { return projection_norm_->forward(projection_->forward(z)); }

torch::Tensor EzV2ModelImpl::predict(const torch::Tensor& projected) { return prediction_->forward(projected); }

}  // namespace qwm::models
