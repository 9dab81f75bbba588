#include "models/critic_trainer.h"

#include <c10/util/string_utils.h>
#include <torch/torch.h>

#include <cmath>
#include <memory>
#include <string>

#include "models/detail/shapes.h"

namespace qwm::models {

namespace {

const char* address_in(const torch::Tensor& flat, int64_t offset) {
  return static_cast<const char*>(flat.data_ptr()) + offset * flat.element_size();
}

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define QWM_CPU_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define QWM_CPU_CLONES
#endif

// Adam then Polyak over [0, n) of the flat float32 buffers in one pass (the bfloat16 mode's update
// on the CPU; docs/performance.md, "bfloat16 critic update"): the arithmetic of apply()'s op
// sequence below, element by element, so five buffers stream through memory once, not ten times.
// (This file is built with -fno-math-errno, models/CMakeLists.txt, so that the square root here may
// be vectorised; v >= 0, so errno never matters, and no result changes.)
QWM_CPU_CLONES void adam_polyak_rows(float* __restrict__ parameter, float* __restrict__ target,
                                     const float* __restrict__ gradient, float* __restrict__ exp_avg,
                                     float* __restrict__ exp_avg_sq, int64_t n, float beta1, float beta2, float step_size,
                                     float inverse_sqrt_correction2, float eps, float tau) {
  for (int64_t i = 0; i < n; ++i) {
    const float g = gradient[i];
    const float m = exp_avg[i] * beta1 + g * (1 - beta1);
    const float v = exp_avg_sq[i] * beta2 + g * g * (1 - beta2);
    exp_avg[i] = m;
    exp_avg_sq[i] = v;
    const float p = parameter[i] - step_size * m / (std::sqrt(v) * inverse_sqrt_correction2 + eps);
    parameter[i] = p;
    target[i] += tau * (p - target[i]);
  }
}

// torch::optim::Adam keys its per-parameter state by the parameter's TensorImpl (which set_data keeps).
std::string state_key(const torch::Tensor& parameter) {
  return c10::guts::to_string(parameter.unsafeGetTensorImpl());
}

}  // namespace

CriticTrainer::CriticTrainer(CriticEnsemble online, CriticEnsemble target, torch::optim::AdamOptions options,
                             c10::ScalarType compute_dtype)
    : online_(std::move(online)),
      target_(std::move(target)),
      optimizer_(online_->parameters(), options),
      online_parameters_(online_->parameters()),
      target_parameters_(target_->parameters()) {
  detail::require(options.weight_decay() == 0.0 && !options.amsgrad(),
                  "CriticTrainer: plain Adam only (weight_decay 0, amsgrad off)");
  detail::require(online_->buffers().empty() && target_->buffers().empty(),
                  "CriticTrainer: the critic has buffers, which one flat buffer of parameters cannot hold");
  detail::require(online_parameters_.size() == target_parameters_.size(),
                  "CriticTrainer: the target has other parameters than the online critic");
  int64_t total = 0;
  for (size_t i = 0; i < online_parameters_.size(); ++i) {
    const auto& p = online_parameters_[i];
    detail::require(p.sizes().equals(target_parameters_[i].sizes()) &&
                        p.scalar_type() == online_parameters_.front().scalar_type() &&
                        p.device() == online_parameters_.front().device() &&
                        target_parameters_[i].device() == p.device(),
                    "CriticTrainer: parameter " + std::to_string(i) +
                        " differs between online and target (shape, type or device) or from the first");
    state_keys_.push_back(state_key(p));
    offsets_.push_back(total);
    total += p.numel();
  }
  const auto flat_options = online_parameters_.front().options().requires_grad(false);
  online_flat_ = torch::empty({total}, flat_options);
  target_flat_ = torch::empty({total}, flat_options);
  gradient_flat_ = torch::zeros({total}, flat_options);
  exp_avg_flat_ = torch::zeros({total}, flat_options);
  exp_avg_sq_flat_ = torch::zeros({total}, flat_options);
  denominator_ = torch::empty({total}, flat_options);
  for (size_t i = 0; i < online_parameters_.size(); ++i)
    gradient_views_.push_back(gradient_flat_.narrow(0, offsets_[i], online_parameters_[i].numel())
                                  .view(online_parameters_[i].sizes()));
  bind();
  online_->network()->set_compute_dtype(compute_dtype);
  target_->network()->set_compute_dtype(compute_dtype);
}

void CriticTrainer::bind() {
  auto& states = optimizer_.state();
  bool moved = false;
  for (size_t i = 0; i < online_parameters_.size() && !moved; ++i) {
    const auto& p = online_parameters_[i];
    const auto found = states.find(state_keys_[i]);
    const auto* state = found == states.end() ? nullptr : static_cast<torch::optim::AdamParamState*>(found->second.get());
    moved = p.data_ptr() != address_in(online_flat_, offsets_[i]) ||
            target_parameters_[i].data_ptr() != address_in(target_flat_, offsets_[i]) ||
            !p.grad().defined() || p.grad().data_ptr() != address_in(gradient_flat_, offsets_[i]) ||
            state == nullptr || state->exp_avg().data_ptr() != address_in(exp_avg_flat_, offsets_[i]) ||
            state->exp_avg_sq().data_ptr() != address_in(exp_avg_sq_flat_, offsets_[i]);
  }
  if (!moved) return;

  torch::NoGradGuard no_grad;
  const auto first = states.find(state_keys_.front());
  adam_steps_ = first == states.end() ? 0 : static_cast<torch::optim::AdamParamState&>(*first->second).step();
  for (size_t i = 0; i < online_parameters_.size(); ++i) {
    torch::Tensor& p = online_parameters_[i];
    const auto view = [&](const torch::Tensor& flat) { return flat.narrow(0, offsets_[i], p.numel()).view(p.sizes()); };
    const auto rebind = [&](torch::Tensor& tensor, const torch::Tensor& flat) {
      if (tensor.data_ptr() == address_in(flat, offsets_[i])) return;
      const torch::Tensor slot = view(flat);
      slot.copy_(tensor);
      tensor.set_data(slot);
    };
    rebind(p, online_flat_);
    rebind(target_parameters_[i], target_flat_);
    p.mutable_grad() = gradient_views_[i];
    auto& slot = states[state_keys_[i]];
    if (!slot) {
      auto fresh = std::make_unique<torch::optim::AdamParamState>();
      fresh->step(adam_steps_);
      fresh->exp_avg(view(exp_avg_flat_).zero_());
      fresh->exp_avg_sq(view(exp_avg_sq_flat_).zero_());
      slot = std::move(fresh);
      continue;
    }
    auto& state = static_cast<torch::optim::AdamParamState&>(*slot);
    if (state.exp_avg().data_ptr() != address_in(exp_avg_flat_, offsets_[i]))
      state.exp_avg(view(exp_avg_flat_).copy_(state.exp_avg()));
    if (state.exp_avg_sq().data_ptr() != address_in(exp_avg_sq_flat_, offsets_[i]))
      state.exp_avg_sq(view(exp_avg_sq_flat_).copy_(state.exp_avg_sq()));
  }
}

CriticTrainer::Step CriticTrainer::compute_gradients(const torch::Tensor& s, const torch::Tensor& a,
                                                     const torch::Tensor& q_target) {
  const auto& o = online_->options();
  detail::require(s.dim() == 2 && a.dim() == 2 && s.size(-1) == o.state_dim && a.size(-1) == o.action_dim &&
                      a.size(0) == s.size(0) && q_target.dim() == 1 && q_target.size(0) == s.size(0),
                  "CriticTrainer: expected s [B, " + std::to_string(o.state_dim) + "], a [B, " +
                      std::to_string(o.action_dim) + "] and q_target [B], got " + detail::shape_string(s) + ", " +
                      detail::shape_string(a) + " and " + detail::shape_string(q_target));
  bind();
  StackedMLP& network = online_->network();
  // Autograd where the hand-written backward does not reach: other activations, and inputs that
  // want a gradient themselves (a pixel encoder learning through the critic's loss).
  const bool inputs_learn = torch::GradMode::is_enabled() && (s.requires_grad() || a.requires_grad());
  if (!network->has_manual_backward() || inputs_learn) {  // its gradients accumulate into the flat buffer
    gradient_flat_.zero_();
    const torch::Tensor q = online_->forward(s, a);
    const torch::Tensor loss = (q - q_target.detach().unsqueeze(0)).square().mean();
    loss.backward();
    return {loss.detach(), q.detach().mean()};
  }
  torch::NoGradGuard no_grad;
  StackedMLPImpl::Tape tape;
  const torch::Tensor q = network->forward_with_tape(torch::cat({s, a}, -1), tape);  // [E, B, 1]
  const torch::Tensor error = q - q_target.view({1, -1, 1});
  network->backward(tape, error * (2.0 / static_cast<double>(error.numel())), gradient_views_);
  return {error.square().mean(), q.mean()};
}

void CriticTrainer::apply(double tau) {
  detail::require(tau >= 0.0 && tau <= 1.0, "CriticTrainer: tau must be in [0, 1], got " + std::to_string(tau));
  bind();
  torch::NoGradGuard no_grad;
  // torch::optim::Adam::step's arithmetic, once over the flat buffers instead of per parameter.
  const auto& options = static_cast<const torch::optim::AdamOptions&>(optimizer_.param_groups().front().options());
  const auto [beta1, beta2] = options.betas();
  ++adam_steps_;
  const double correction1 = 1 - std::pow(beta1, static_cast<double>(adam_steps_));
  const double correction2 = 1 - std::pow(beta2, static_cast<double>(adam_steps_));
  const bool fused = online_->network()->compute_dtype() == torch::kBFloat16 && online_flat_.device().is_cpu() &&
                     online_flat_.scalar_type() == torch::kFloat32;
  if (fused) {  // bf16 mode only: float32 keeps the op sequence below, bit for bit
    adam_polyak_rows(online_flat_.data_ptr<float>(), target_flat_.data_ptr<float>(), gradient_flat_.data_ptr<float>(),
                     exp_avg_flat_.data_ptr<float>(), exp_avg_sq_flat_.data_ptr<float>(), online_flat_.numel(),
                     static_cast<float>(beta1), static_cast<float>(beta2),
                     static_cast<float>(options.lr() / correction1), static_cast<float>(1 / std::sqrt(correction2)),
                     static_cast<float>(options.eps()), static_cast<float>(tau));
  } else {
    exp_avg_flat_.mul_(beta1).add_(gradient_flat_, 1 - beta1);
    exp_avg_sq_flat_.mul_(beta2).addcmul_(gradient_flat_, gradient_flat_, 1 - beta2);
    at::sqrt_out(denominator_, exp_avg_sq_flat_);
    denominator_.div_(std::sqrt(correction2)).add_(options.eps());
    online_flat_.addcdiv_(exp_avg_flat_, denominator_, -options.lr() / correction1);
    target_flat_.lerp_(online_flat_, tau);  // target <- target + tau (online - target)
  }
  auto& states = optimizer_.state();
  for (const auto& key : state_keys_) static_cast<torch::optim::AdamParamState&>(*states.at(key)).step(adam_steps_);
  // Both were written through the flat buffers, which the networks' bf16 copies cannot see.
  online_->network()->weights_changed();
  target_->network()->weights_changed();
}

CriticTrainer::Step CriticTrainer::step(const torch::Tensor& s, const torch::Tensor& a, const torch::Tensor& q_target,
                                        double tau) {
  detail::require(tau >= 0.0 && tau <= 1.0, "CriticTrainer: tau must be in [0, 1], got " + std::to_string(tau));  // before any work
  const Step result = compute_gradients(s, a, q_target);
  apply(tau);
  return result;
}

}  // namespace qwm::models
