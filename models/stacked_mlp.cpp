#include "models/stacked_mlp.h"

#include <torch/torch.h>

#include <cmath>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"

namespace qwm::models {

void StackedMLPOptions::validate() const {
  detail::require_positive(ensemble_size, "StackedMLPOptions.ensemble_size");
  detail::require_positive(input_dim, "StackedMLPOptions.input_dim");
  detail::require_positive_sizes(hidden_sizes, "StackedMLPOptions.hidden_sizes");
  detail::require_positive(output_dim, "StackedMLPOptions.output_dim");
}

MLPOptions StackedMLPOptions::member_options() const {
  MLPOptions o;
  o.input_dim = input_dim;
  o.hidden_sizes = hidden_sizes;
  o.output_dim = output_dim;
  o.layer_norm = layer_norm;
  o.activation = activation;
  return o;
}

void to_json(nlohmann::json& json, const StackedMLPOptions& o) {
  json = {{"ensemble_size", o.ensemble_size}, {"input_dim", o.input_dim},
          {"hidden_sizes", o.hidden_sizes},   {"output_dim", o.output_dim},
          {"layer_norm", o.layer_norm},       {"activation", o.activation}};
}

void from_json(const nlohmann::json& json, StackedMLPOptions& o) {
  const std::string what = "StackedMLPOptions";
  detail::check_known_keys(json, {"ensemble_size", "input_dim", "hidden_sizes", "output_dim",
                                  "layer_norm", "activation"}, what);
  detail::read_key(json, "ensemble_size", o.ensemble_size, what);
  detail::read_key(json, "input_dim", o.input_dim, what);
  detail::read_key(json, "hidden_sizes", o.hidden_sizes, what);
  detail::read_key(json, "output_dim", o.output_dim, what);
  detail::read_key(json, "layer_norm", o.layer_norm, what);
  detail::read_key(json, "activation", o.activation, what);
  o.validate();
}

StackedMLPImpl::StackedMLPImpl(StackedMLPOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void StackedMLPImpl::reset() {
  weights_.clear();
  biases_.clear();
  gains_.clear();
  shifts_.clear();
  weight_index_.clear();
  bias_index_.clear();
  gain_index_.clear();
  shift_index_.clear();
  size_t registered = 0;
  const int64_t members = options_.ensemble_size;
  std::vector<int64_t> sizes{options_.input_dim};
  sizes.insert(sizes.end(), options_.hidden_sizes.begin(), options_.hidden_sizes.end());
  sizes.push_back(options_.output_dim);
  torch::NoGradGuard no_grad;
  for (size_t l = 0; l + 1 < sizes.size(); ++l) {
    const int64_t in = sizes[l], out = sizes[l + 1];
    // Same distribution as torch::nn::Linear's default init: U(-1/sqrt(in), 1/sqrt(in)).
    const double bound = 1.0 / std::sqrt(static_cast<double>(in));
    const std::string suffix = std::to_string(l);
    weights_.push_back(register_parameter(
        "weight_" + suffix, torch::empty({members, in, out}).uniform_(-bound, bound)));
    weight_index_.push_back(registered++);
    biases_.push_back(register_parameter(
        "bias_" + suffix, torch::empty({members, 1, out}).uniform_(-bound, bound)));
    bias_index_.push_back(registered++);
    const bool hidden = l + 2 < sizes.size();
    if (hidden && options_.layer_norm) {
      gains_.push_back(register_parameter("norm_weight_" + suffix, torch::ones({members, 1, out})));
      gain_index_.push_back(registered++);
      shifts_.push_back(register_parameter("norm_bias_" + suffix, torch::zeros({members, 1, out})));
      shift_index_.push_back(registered++);
    }
  }
}

torch::Tensor StackedMLPImpl::run(torch::Tensor x, const std::vector<torch::Tensor>& weights,
                                  const std::vector<torch::Tensor>& biases,
                                  const std::vector<torch::Tensor>& gains,
                                  const std::vector<torch::Tensor>& shifts) const {
  const int64_t members = weights.front().size(0);
  detail::require_last_dim(x, options_.input_dim, "StackedMLP input");
  if (x.dim() == 2) {
    x = x.unsqueeze(0).expand({members, x.size(0), x.size(1)});
  } else {
    detail::require(x.dim() == 3 && x.size(0) == members,
                    "StackedMLP input: expected [B, " + std::to_string(options_.input_dim) +
                        "] or [" + std::to_string(members) + ", B, " +
                        std::to_string(options_.input_dim) + "], got " + detail::shape_string(x));
  }
  torch::Tensor h = x;
  const size_t hidden_layers = weights.size() - 1;
  for (size_t l = 0; l < hidden_layers; ++l) {
    h = torch::baddbmm(biases[l], h, weights[l]);
    if (options_.layer_norm) {
      // Per-member affine LayerNorm: normalise over features, then each member's own gain/shift.
      h = torch::addcmul(shifts[l], torch::layer_norm(h, {h.size(-1)}), gains[l]);
    }
    h = apply_activation(h, options_.activation);
  }
  return torch::baddbmm(biases.back(), h, weights.back());
}

torch::Tensor StackedMLPImpl::forward(const torch::Tensor& x) {
  return run(x, weights_, biases_, gains_, shifts_);
}

torch::Tensor StackedMLPImpl::forward_members(const torch::Tensor& x, const torch::Tensor& members) {
  detail::require(members.defined() && members.dim() == 1 && members.numel() >= 1,
                  "StackedMLP::forward_members: members must be a non-empty 1-D index tensor, got " +
                      detail::shape_string(members));
  const torch::Tensor index = members.to(weights_.front().device(), torch::kLong);
  auto select = [&](const std::vector<torch::Tensor>& params) {
    std::vector<torch::Tensor> chosen;
    chosen.reserve(params.size());
    for (const auto& p : params) chosen.push_back(p.index_select(0, index));
    return chosen;
  };
  return run(x, select(weights_), select(biases_), select(gains_), select(shifts_));
}

namespace {
constexpr double kLayerNormEps = 1e-5;  // torch::layer_norm's default, as run() uses it
}  // namespace

torch::Tensor StackedMLPImpl::forward_with_tape(const torch::Tensor& x, Tape& tape) const {
  detail::require(has_manual_backward(),
                  "StackedMLP::forward_with_tape: the hand-written backward covers ReLU only, this network uses " +
                      activation_name(options_.activation));
  detail::require_last_dim(x, options_.input_dim, "StackedMLP input");
  const int64_t members = options_.ensemble_size;
  detail::require(x.dim() == 2 || (x.dim() == 3 && x.size(0) == members),
                  "StackedMLP::forward_with_tape: expected [B, in] or [E, B, in], got " + detail::shape_string(x));
  torch::NoGradGuard no_grad;
  tape = Tape{};
  tape.input = x.dim() == 2 ? x.unsqueeze(0).expand({members, x.size(0), x.size(1)}) : x;
  torch::Tensor h = tape.input;
  for (size_t l = 0; l + 1 < weights_.size(); ++l) {
    torch::Tensor z = torch::baddbmm(biases_[l], h, weights_[l]);
    if (options_.layer_norm) {
      auto [normalized, mean, rstd] = at::native_layer_norm(z, {z.size(-1)}, {}, {}, kLayerNormEps);
      tape.pre_norm.push_back(z);
      tape.normalized.push_back(normalized);
      tape.mean.push_back(mean);
      tape.rstd.push_back(rstd);
      z = torch::addcmul(shifts_[l], normalized, gains_[l]);
    }
    h = z.relu_();
    tape.outputs.push_back(h);
  }
  return torch::baddbmm(biases_.back(), h, weights_.back());
}

void StackedMLPImpl::backward(const Tape& tape, const torch::Tensor& output_gradient,
                              const std::vector<torch::Tensor>& gradients) const {
  const size_t layers = weights_.size();
  detail::require(tape.outputs.size() + 1 == layers &&
                      gradients.size() == weights_.size() + biases_.size() + gains_.size() + shifts_.size(),
                  "StackedMLP::backward: the tape or the gradient list does not fit this network");
  torch::NoGradGuard no_grad;
  const int64_t batch_dim[] = {1};
  // Each gradient is summed over the batch (dim 1) or a bmm, written in place into its slot.
  const auto sum_into = [&](size_t index, const torch::Tensor& value) {
    torch::Tensor slot = gradients[index];
    at::sum_out(slot, value, at::IntArrayRef(batch_dim), /*keepdim=*/true);
  };
  torch::Tensor grad = output_gradient;  // d loss / d (pre-activation output of layer l)
  for (size_t l = layers; l-- > 0;) {
    if (l + 1 < layers) {
      grad = at::threshold_backward(grad, tape.outputs[l], 0);  // ReLU
      if (options_.layer_norm) {
        sum_into(gain_index_[l], grad * tape.normalized[l]);
        sum_into(shift_index_[l], grad);
        grad = std::get<0>(at::native_layer_norm_backward(grad * gains_[l], tape.pre_norm[l],
                                                          {grad.size(-1)}, tape.mean[l], tape.rstd[l], {}, {},
                                                          {true, false, false}));
      }
    }
    const torch::Tensor& input = l == 0 ? tape.input : tape.outputs[l - 1];
    torch::Tensor weight_slot = gradients[weight_index_[l]];
    at::bmm_out(weight_slot, input.transpose(1, 2), grad);
    sum_into(bias_index_[l], grad);
    if (l > 0) grad = torch::bmm(grad, weights_[l].transpose(1, 2));  // d loss / d (output of layer l - 1)
  }
}

MLP StackedMLPImpl::member(int64_t e) const {
  detail::require(e >= 0 && e < options_.ensemble_size,
                  "StackedMLP::member: index " + std::to_string(e) + " out of range [0, " +
                      std::to_string(options_.ensemble_size) + ")");
  MLP mlp(options_.member_options());
  mlp->to(weights_.front().device(), weights_.front().scalar_type());
  torch::NoGradGuard no_grad;
  for (size_t l = 0; l < weights_.size(); ++l) {
    mlp->linears()[l]->weight.copy_(weights_[l][e].t());
    mlp->linears()[l]->bias.copy_(biases_[l][e].squeeze(0));
  }
  for (size_t l = 0; l < gains_.size(); ++l) {
    mlp->norms()[l]->weight.copy_(gains_[l][e].squeeze(0));
    mlp->norms()[l]->bias.copy_(shifts_[l][e].squeeze(0));
  }
  return mlp;
}

void StackedMLPImpl::set_member(int64_t e, const MLP& mlp) {
  detail::require(e >= 0 && e < options_.ensemble_size,
                  "StackedMLP::set_member: index " + std::to_string(e) + " out of range [0, " +
                      std::to_string(options_.ensemble_size) + ")");
  const MLPOptions& o = mlp->options();
  const MLPOptions expected = options_.member_options();
  detail::require(o.input_dim == expected.input_dim && o.hidden_sizes == expected.hidden_sizes &&
                      o.output_dim == expected.output_dim && o.layer_norm == expected.layer_norm,
                  "StackedMLP::set_member: the MLP's sizes differ from the ensemble member's");
  torch::NoGradGuard no_grad;
  for (size_t l = 0; l < weights_.size(); ++l) {
    weights_[l][e].copy_(mlp->linears()[l]->weight.t());
    biases_[l][e].copy_(mlp->linears()[l]->bias.unsqueeze(0));
  }
  for (size_t l = 0; l < gains_.size(); ++l) {
    gains_[l][e].copy_(mlp->norms()[l]->weight.unsqueeze(0));
    shifts_[l][e].copy_(mlp->norms()[l]->bias.unsqueeze(0));
  }
}

}  // namespace qwm::models
