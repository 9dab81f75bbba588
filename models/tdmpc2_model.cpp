#include "models/tdmpc2_model.h"

#include <torch/torch.h>

#include <cmath>

#include "models/detail/validate.h"
#include "models/module_utils.h"

namespace qwm::models {

void TdMpc2ModelOptions::validate() const {
  const std::string what = "TdMpc2ModelOptions.";
  detail::require_positive(state_dim, what + "state_dim");
  detail::require_positive(action_dim, what + "action_dim");
  detail::require_positive(latent_dim, what + "latent_dim");
  detail::require_positive(encoder_dim, what + "encoder_dim");
  detail::require_positive(encoder_layers, what + "encoder_layers");
  detail::require_positive(mlp_dim, what + "mlp_dim");
  detail::require_positive(simnorm_group, what + "simnorm_group");
  if (latent_dim % simnorm_group != 0)
    throw std::invalid_argument(what + "simnorm_group (" + std::to_string(simnorm_group) +
                                ") must divide latent_dim (" + std::to_string(latent_dim) + ")");
  if (q_heads < 2) throw std::invalid_argument(what + "q_heads must be >= 2 (targets use a random pair), got " + std::to_string(q_heads));
  two_hot.validate();
  detail::require_less(log_std_min, log_std_max, what + "log_std_min", what + "log_std_max");
}

namespace {

MLP make_mlp(int64_t in, std::vector<int64_t> hidden, int64_t out) {
  MLPOptions o;
  o.input_dim = in;
  o.hidden_sizes = std::move(hidden);
  o.output_dim = out;
  o.layer_norm = true;
  o.activation = Activation::Mish;
  return MLP(o);
}

// TD-MPC2's init: weights N(0, 0.02), biases 0 (LayerNorms keep gain 1, shift 0).
void init_linears(torch::nn::Module& module) {
  torch::NoGradGuard no_grad;
  for (auto& p : module.named_parameters(true)) {
    const auto& name = p.key();
    if (name.find("norm") != std::string::npos) continue;
    if (name.find("weight") != std::string::npos)
      p.value().normal_(0, 0.02);
    else
      p.value().zero_();
  }
}

torch::Tensor joined(const torch::Tensor& z, const torch::Tensor& a) { return torch::cat({z, a.to(z.dtype())}, -1); }

}  // namespace

TdMpc2ModelImpl::TdMpc2ModelImpl(TdMpc2ModelOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void TdMpc2ModelImpl::reset() {
  const auto& o = options_;
  const int64_t L = o.latent_dim, A = o.action_dim, bins = o.two_hot.bins;
  encoder_ = register_module("encoder", make_mlp(o.state_dim, std::vector<int64_t>(std::max<int64_t>(o.encoder_layers - 1, 1), o.encoder_dim), L));
  encoder_norm_ = register_module("encoder_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({L})));
  dynamics_ = register_module("dynamics", make_mlp(L + A, {o.mlp_dim, o.mlp_dim}, L));
  dynamics_norm_ = register_module("dynamics_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({L})));
  reward_ = register_module("reward", make_mlp(L + A, {o.mlp_dim, o.mlp_dim}, bins));
  prior_ = register_module("prior", make_mlp(L, {o.mlp_dim, o.mlp_dim}, 2 * A));
  StackedMLPOptions q;
  q.ensemble_size = o.q_heads;
  q.input_dim = L + A;
  q.hidden_sizes = {o.mlp_dim, o.mlp_dim};
  q.output_dim = bins;
  q.layer_norm = true;
  q.activation = Activation::Mish;
  q_ = register_module("q", StackedMLP(q));
  init_linears(*this);
  {
    torch::NoGradGuard no_grad;
    reward_->linears().back()->weight.zero_();
    q_->named_parameters()["weight_2"].zero_();
  }
  target_q_ = register_module("target_q", deep_copy(q_));
  set_requires_grad(*target_q_, false);
}

torch::Tensor TdMpc2ModelImpl::latent(MLP& net, torch::nn::LayerNorm& norm, const torch::Tensor& x) {
  return simnorm(norm->forward(net->forward(x)), options_.simnorm_group);
}

torch::Tensor TdMpc2ModelImpl::encode(const torch::Tensor& obs) { return latent(encoder_, encoder_norm_, obs); }

torch::Tensor TdMpc2ModelImpl::next(const torch::Tensor& z, const torch::Tensor& a) {
  return latent(dynamics_, dynamics_norm_, joined(z, a));
}

torch::Tensor TdMpc2ModelImpl::reward_logits(const torch::Tensor& z, const torch::Tensor& a) {
  return reward_->forward(joined(z, a));
}

torch::Tensor TdMpc2ModelImpl::q_logits(const torch::Tensor& z, const torch::Tensor& a, bool target) {
  const auto x = joined(z, a);
  auto lead = x.sizes().vec();
  lead.pop_back();
  auto out = (target ? target_q_ : q_)->forward(x.reshape({-1, x.size(-1)}));  // [E, N, bins]
  std::vector<int64_t> shape{out.size(0)};
  shape.insert(shape.end(), lead.begin(), lead.end());
  shape.push_back(out.size(-1));
  return out.reshape(shape);
}

torch::Tensor TdMpc2ModelImpl::q_of_random_pair(const torch::Tensor& z, const torch::Tensor& a, bool target,
                                                bool take_min, at::Generator& generator) {
  const auto pair = torch::randperm(options_.q_heads, generator, torch::TensorOptions().dtype(torch::kLong)).slice(0, 0, 2);
  const auto x = joined(z, a);
  auto lead = x.sizes().vec();
  lead.pop_back();
  const auto logits = (target ? target_q_ : q_)->forward_members(x.reshape({-1, x.size(-1)}), pair.to(x.device()));
  const auto q = options_.two_hot.decode(logits);  // [2, N]
  return (take_min ? std::get<0>(q.min(0)) : q.mean(0)).reshape(lead);
}

PriorSample TdMpc2ModelImpl::prior(const torch::Tensor& z, at::Generator& generator) {
  const auto out = prior_->forward(z).chunk(2, -1);
  const auto& mean = out[0];
  const auto log_std =
      options_.log_std_min + 0.5 * (options_.log_std_max - options_.log_std_min) * (torch::tanh(out[1]) + 1);
  const auto eps = torch::randn(mean.sizes(), generator, mean.options());
  // TD-MPC2 scales the Gaussian's log-density (before the squash) by the action size.
  const auto log_density = (-0.5 * eps.pow(2) - log_std - 0.5 * std::log(2 * M_PI)).sum(-1);
  const double size = static_cast<double>(options_.action_dim);
  return {torch::tanh(mean + eps * log_std.exp()), torch::tanh(mean), -size * log_density};
}

std::vector<torch::Tensor> TdMpc2ModelImpl::model_parameters() const {
  std::vector<torch::Tensor> out;
  for (const auto* module : std::initializer_list<const torch::nn::Module*>{
           dynamics_.get(), dynamics_norm_.get(), reward_.get(), q_.get()})
    for (const auto& p : module->parameters()) out.push_back(p);
  return out;
}

std::vector<torch::Tensor> TdMpc2ModelImpl::encoder_parameters() const {
  auto out = encoder_->parameters();
  for (const auto& p : encoder_norm_->parameters()) out.push_back(p);
  return out;
}

void TdMpc2ModelImpl::update_target_q(double tau) { polyak_update(*target_q_, *q_, tau); }

}  // namespace qwm::models
