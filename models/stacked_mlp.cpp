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

namespace {

constexpr c10::ScalarType kLow = c10::ScalarType::BFloat16;

torch::Tensor to_low(const torch::Tensor& x) { return x.scalar_type() == kLow ? x : x.to(kLow); }

// x @ weight + bias with bf16 operands (x, weight_low) and a float32 result: oneDNN's bf16 GEMM
// accumulates in float32 and rounds its output to bf16, which is widened before the float32 bias
// is added. (A bf16 + float32 add in one call is ~100x slower here than the two, so it is two.)
torch::Tensor low_linear(const torch::Tensor& x_low, const torch::Tensor& weight_low, const torch::Tensor& bias) {
  return torch::bmm(x_low, weight_low).to(torch::kFloat32).add_(bias);
}

}  // namespace

void StackedMLPImpl::set_compute_dtype(c10::ScalarType dtype) {
  detail::require(dtype == torch::kFloat32 || dtype == kLow,
                  std::string("StackedMLP::set_compute_dtype: float32 or bfloat16, got ") + c10::toString(dtype));
  detail::require(dtype == torch::kFloat32 || weights_.front().scalar_type() == torch::kFloat32,
                  "StackedMLP::set_compute_dtype: bfloat16 compute needs float32 parameters (the master weights)");
  compute_dtype_ = dtype;
  weights_changed();
}

void StackedMLPImpl::weights_changed() const {
  std::lock_guard<std::mutex> lock(low_precision_.mutex);
  low_precision_.stale = true;
}

std::vector<torch::Tensor> StackedMLPImpl::low_precision_weights() const {
  if (compute_dtype_ != kLow || torch::GradMode::is_enabled()) return {};
  std::lock_guard<std::mutex> lock(low_precision_.mutex);
  auto& copies = low_precision_.copies;
  copies.resize(weights_.size());
  std::vector<torch::Tensor> low;
  low.reserve(weights_.size());
  for (size_t l = 0; l < weights_.size(); ++l) {
    const torch::Tensor& w = weights_[l];
    auto& copy = copies[l];
    if (low_precision_.stale || !copy.low.defined() || copy.data != w.data_ptr() || copy.version != w._version()) {
      // Made outside inference mode, so the copy is an ordinary tensor wherever it is used later.
      c10::InferenceMode normal(false);
      torch::NoGradGuard no_grad;
      copy.source = w.detach();
      copy.data = w.data_ptr();
      copy.version = w._version();
      copy.low = w.detach().to(kLow);
    }
    low.push_back(copy.low);
  }
  low_precision_.stale = false;
  return low;
}

torch::Tensor StackedMLPImpl::run(torch::Tensor x, const std::vector<torch::Tensor>& weights,
                                  const std::vector<torch::Tensor>& biases,
                                  const std::vector<torch::Tensor>& gains,
                                  const std::vector<torch::Tensor>& shifts,
                                  const std::vector<torch::Tensor>& low_weights) const {
  const bool low = !low_weights.empty();
  if (low) x = to_low(x);  // before the expansion below: one copy of a 2-D input, not E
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
    h = low ? low_linear(to_low(h), low_weights[l], biases[l]) : torch::baddbmm(biases[l], h, weights[l]);
    if (options_.layer_norm) {
      // Per-member affine LayerNorm: normalise over features, then each member's own gain/shift.
      h = torch::addcmul(shifts[l], torch::layer_norm(h, {h.size(-1)}), gains[l]);
    }
    h = apply_activation(h, options_.activation);
  }
  return low ? low_linear(to_low(h), low_weights.back(), biases.back()) : torch::baddbmm(biases.back(), h, weights.back());
}

torch::Tensor StackedMLPImpl::forward(const torch::Tensor& x) {
  return run(x, weights_, biases_, gains_, shifts_, low_precision_weights());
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
  return run(x, select(weights_), select(biases_), select(gains_), select(shifts_), select(low_precision_weights()));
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
  const auto expand = [&](const torch::Tensor& t) {
    return t.dim() == 2 ? t.unsqueeze(0).expand({members, t.size(0), t.size(1)}) : t;
  };
  tape.input = expand(x);
  tape.low_weights = low_precision_weights();
  const bool low = !tape.low_weights.empty();
  // The bf16 operand of each layer: kept for the weight gradient x^T g in backward().
  const auto low_input = [&](const torch::Tensor& h) -> const torch::Tensor& {
    tape.low_inputs.push_back(tape.low_inputs.empty() ? expand(to_low(x)) : to_low(h));
    return tape.low_inputs.back();
  };
  const auto linear = [&](const torch::Tensor& h, size_t l) {
    return low ? low_linear(low_input(h), tape.low_weights[l], biases_[l]) : torch::baddbmm(biases_[l], h, weights_[l]);
  };
  torch::Tensor h = tape.input;
  for (size_t l = 0; l + 1 < weights_.size(); ++l) {
    torch::Tensor z = linear(h, l);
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
  return linear(h, weights_.size() - 1);
}

void StackedMLPImpl::backward(const Tape& tape, const torch::Tensor& output_gradient,
                              const std::vector<torch::Tensor>& gradients) const {
  const size_t layers = weights_.size();
  detail::require(tape.outputs.size() + 1 == layers &&
                      gradients.size() == weights_.size() + biases_.size() + gains_.size() + shifts_.size(),
                  "StackedMLP::backward: the tape or the gradient list does not fit this network");
  const bool low = !tape.low_weights.empty();
  detail::require(!low || (tape.low_inputs.size() == layers && tape.low_weights.size() == layers),
                  "StackedMLP::backward: the bfloat16 tape does not fit this network");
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
    torch::Tensor weight_slot = gradients[weight_index_[l]];
    sum_into(bias_index_[l], grad);
    if (low) {  // the same two products with bf16 operands; the results widened to float32
      const torch::Tensor grad_low = grad.to(kLow);
      weight_slot.copy_(torch::bmm(tape.low_inputs[l].transpose(1, 2), grad_low));
      if (l > 0) grad = torch::bmm(grad_low, tape.low_weights[l].transpose(1, 2)).to(torch::kFloat32);
      continue;
    }
    const torch::Tensor& input = l == 0 ? tape.input : tape.outputs[l - 1];
    at::bmm_out(weight_slot, input.transpose(1, 2), grad);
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
