#include "models/stacked_mlp.h"

#include <torch/torch.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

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
constexpr float kFusedLayerNormEps = 1e-5f;  // torch::layer_norm's default, as run() and forward_with_tape use it

torch::Tensor to_low(const torch::Tensor& x) { return x.scalar_type() == kLow ? x : x.to(kLow); }

// x @ weight + bias with bf16 operands (x, weight_low) and a float32 result: oneDNN's bf16 GEMM
// accumulates in float32 and rounds its output to bf16, which is widened before the float32 bias
// is added. (A bf16 + float32 add in one call is ~100x slower here than the two, so it is two.)
torch::Tensor low_linear(const torch::Tensor& x_low, const torch::Tensor& weight_low, const torch::Tensor& bias) {
  return torch::bmm(x_low, weight_low).to(torch::kFloat32).add_(bias);
}

// The bf16 path's elementwise work between the GEMMs, fused into one pass over each row (of
// `width` features) on the CPU, where LibTorch 1.13 would make a pass per op
// (docs/performance.md, "bfloat16 critic update"). Compiled for AVX-512, AVX2 and plain x86-64
// and picked at load time where GCC can do that.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define QWM_CPU_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define QWM_CPU_CLONES
#endif

inline float widen(uint16_t bits) {
  const uint32_t wide = static_cast<uint32_t>(bits) << 16;
  float value;
  std::memcpy(&value, &wide, sizeof value);
  return value;
}

inline uint16_t narrow(float value) {  // round to nearest even, as c10::BFloat16 (NaN kept a NaN)
  uint32_t bits;
  std::memcpy(&bits, &value, sizeof bits);
  const uint32_t rounded = (bits + (((bits >> 16) & 1u) + 0x7FFFu)) >> 16;
  return value != value ? uint16_t{0x7FC0} : static_cast<uint16_t>(rounded);
}

constexpr int kLanes = 16;

// Sum of x[0, n) in kLanes partial sums (so that the compiler may vectorise it).
QWM_CPU_CLONES float lane_sum(const float* x, int64_t n) {
  float lanes[kLanes] = {};
  int64_t j = 0;
  for (; j + kLanes <= n; j += kLanes)
    for (int k = 0; k < kLanes; ++k) lanes[k] += x[j + k];
  float total = 0;
  for (; j < n; ++j) total += x[j];
  for (float lane : lanes) total += lane;
  return total;
}

// Forward of one hidden layer after its GEMM, per row r: z = mm + bias, LayerNorm of z (float32
// statistics), y = relu(xhat * gain + shift). Writes xhat and rstd (unless null: a forward
// without backward) and y in bf16 (the next GEMM's operand, whose sign is also the ReLU's mask in
// backward).
QWM_CPU_CLONES void norm_relu_forward_rows(const uint16_t* mm, const float* bias, const float* gain,
                                           const float* shift, float* xhat, float* rstd, uint16_t* out,
                                           int64_t rows, int64_t width, float eps) {
  std::vector<float> z(width), centred(width);
  for (int64_t r = 0; r < rows; ++r) {
    const uint16_t* m = mm + r * width;
    for (int64_t j = 0; j < width; ++j) z[j] = widen(m[j]) + bias[j];
    const float mean = lane_sum(z.data(), width) / static_cast<float>(width);
    for (int64_t j = 0; j < width; ++j) {
      z[j] -= mean;
      centred[j] = z[j] * z[j];
    }
    const float inverse_std = 1.0f / std::sqrt(lane_sum(centred.data(), width) / static_cast<float>(width) + eps);
    uint16_t* y = out + r * width;
    if (rstd == nullptr) {
      for (int64_t j = 0; j < width; ++j) {
        const float v = z[j] * inverse_std * gain[j] + shift[j];
        y[j] = narrow(v > 0.0f ? v : 0.0f);
      }
      continue;
    }
    rstd[r] = inverse_std;
    float* x = xhat + r * width;
    for (int64_t j = 0; j < width; ++j) {
      x[j] = z[j] * inverse_std;
      const float v = x[j] * gain[j] + shift[j];
      y[j] = narrow(v > 0.0f ? v : 0.0f);
    }
  }
}

// Backward of the same, per row r, given g = d loss / d y: the ReLU's mask from y (bf16), the
// gradients of gain, shift (summed over rows into gain_grad, shift_grad) and LayerNorm's
// dx = rstd (d - mean(d) - xhat mean(d xhat)) with d = g gain, summed into bias_grad and written in
// bf16 (both GEMMs of the layer's backward take it).
QWM_CPU_CLONES void norm_relu_backward_rows(const float* g, const uint16_t* y, const float* xhat, const float* rstd,
                                            const float* gain, float* gain_grad, float* shift_grad, float* bias_grad,
                                            uint16_t* dx_low, int64_t rows, int64_t width) {
  std::vector<float> d(width), dx(width);
  for (int64_t r = 0; r < rows; ++r) {
    const float* gr = g + r * width;
    const uint16_t* yr = y + r * width;
    const float* x = xhat + r * width;
    for (int64_t j = 0; j < width; ++j) {
      const float masked = (yr[j] != 0 && (yr[j] & 0x8000u) == 0) ? gr[j] : 0.0f;  // relu'(y): y > 0
      gain_grad[j] += masked * x[j];
      shift_grad[j] += masked;
      d[j] = masked * gain[j];
      dx[j] = d[j] * x[j];
    }
    const float mean_d = lane_sum(d.data(), width) / static_cast<float>(width);
    const float mean_dx = lane_sum(dx.data(), width) / static_cast<float>(width);
    const float inverse_std = rstd[r];
    uint16_t* out = dx_low + r * width;
    for (int64_t j = 0; j < width; ++j) {
      const float value = (d[j] - mean_d - x[j] * mean_dx) * inverse_std;
      bias_grad[j] += value;
      out[j] = narrow(value);
    }
  }
}

// Where the fused rows above apply: CPU tensors (contiguous ones are made so by the callers).
bool fused_rows(const torch::Tensor& t) { return t.device().is_cpu(); }

// bias + LayerNorm + affine + ReLU of one layer after its bf16 GEMM `mm` [M, B, H], fused; xhat
// and rstd are filled when defined. Returns y in bf16.
torch::Tensor fused_norm_relu(const torch::Tensor& mm_any, const torch::Tensor& bias_any, const torch::Tensor& gain_any,
                              const torch::Tensor& shift_any, float eps, torch::Tensor* xhat = nullptr,
                              torch::Tensor* rstd = nullptr) {
  const torch::Tensor mm = mm_any.contiguous();
  const int64_t members = mm.size(0), batch = mm.size(1), width = mm.size(2);
  const torch::Tensor bias = bias_any.contiguous(), gain = gain_any.contiguous(), shift = shift_any.contiguous();
  torch::Tensor out = torch::empty(mm.sizes(), mm.options());
  if (xhat) {
    *xhat = torch::empty(mm.sizes(), mm.options().dtype(torch::kFloat32));
    *rstd = torch::empty({members, batch, 1}, xhat->options());
  }
  const auto* mm_bits = reinterpret_cast<const uint16_t*>(mm.data_ptr());
  auto* out_bits = reinterpret_cast<uint16_t*>(out.data_ptr());
  for (int64_t e = 0; e < members; ++e)
    norm_relu_forward_rows(mm_bits + e * batch * width, bias.data_ptr<float>() + e * width,
                           gain.data_ptr<float>() + e * width, shift.data_ptr<float>() + e * width,
                           xhat ? xhat->data_ptr<float>() + e * batch * width : nullptr,
                           xhat ? rstd->data_ptr<float>() + e * batch : nullptr, out_bits + e * batch * width, batch,
                           width, eps);
  return out;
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
    if (low && options_.layer_norm && options_.activation == Activation::ReLU && fused_rows(h)) {
      h = fused_norm_relu(torch::bmm(to_low(h), low_weights[l]), biases[l], gains[l], shifts[l], kFusedLayerNormEps);
      continue;
    }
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
    if (low && options_.layer_norm && fused_rows(h)) {  // bf16 on the CPU: one pass after the GEMM
      torch::Tensor normalized, rstd;
      const torch::Tensor out = fused_norm_relu(torch::bmm(low_input(h), tape.low_weights[l]), biases_[l], gains_[l],
                                                shifts_[l], static_cast<float>(kLayerNormEps), &normalized, &rstd);
      tape.normalized.push_back(normalized);
      tape.rstd.push_back(rstd);
      tape.outputs.push_back(out);  // bf16 here: backward takes the fused path too
      h = out;
      continue;
    }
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
    if (l + 1 < layers && tape.outputs[l].scalar_type() == kLow) {  // the fused rows of forward_with_tape
      const torch::Tensor g = grad.to(torch::kFloat32).contiguous();
      const int64_t members = g.size(0), batch = g.size(1), width = g.size(2);
      const torch::Tensor gain = gains_[l].contiguous();
      torch::Tensor gain_grad = torch::zeros({members, 1, width}, g.options());
      torch::Tensor shift_grad = torch::zeros_like(gain_grad), bias_grad = torch::zeros_like(gain_grad);
      torch::Tensor grad_low = torch::empty(g.sizes(), g.options().dtype(kLow));
      const auto* y_bits = reinterpret_cast<const uint16_t*>(tape.outputs[l].data_ptr());
      auto* dx_bits = reinterpret_cast<uint16_t*>(grad_low.data_ptr());
      for (int64_t e = 0; e < members; ++e)
        norm_relu_backward_rows(g.data_ptr<float>() + e * batch * width, y_bits + e * batch * width,
                                tape.normalized[l].data_ptr<float>() + e * batch * width,
                                tape.rstd[l].data_ptr<float>() + e * batch, gain.data_ptr<float>() + e * width,
                                gain_grad.data_ptr<float>() + e * width, shift_grad.data_ptr<float>() + e * width,
                                bias_grad.data_ptr<float>() + e * width, dx_bits + e * batch * width, batch, width);
      torch::Tensor(gradients[gain_index_[l]]).copy_(gain_grad);
      torch::Tensor(gradients[shift_index_[l]]).copy_(shift_grad);
      torch::Tensor(gradients[bias_index_[l]]).copy_(bias_grad);
      torch::Tensor(gradients[weight_index_[l]]).copy_(torch::bmm(tape.low_inputs[l].transpose(1, 2), grad_low));
      if (l > 0) grad = torch::bmm(grad_low, tape.low_weights[l].transpose(1, 2)).to(torch::kFloat32);
      continue;
    }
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
