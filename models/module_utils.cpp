#include "models/module_utils.h"

#include <torch/torch.h>

#include <string>

namespace qwm::models {

namespace {

std::string shape_text(const torch::Tensor& t) {
  std::string text = "[";
  for (int64_t d = 0; d < t.dim(); ++d) text += (d ? ", " : "") + std::to_string(t.size(d));
  return text + "]";
}

}  // namespace

void polyak_update(torch::nn::Module& target, const torch::nn::Module& online, double tau) {
  if (!(tau >= 0.0 && tau <= 1.0))
    throw std::invalid_argument("polyak_update: tau must be in [0, 1], got " + std::to_string(tau));
  torch::NoGradGuard no_grad;
  const auto target_params = target.named_parameters(/*recurse=*/true);
  const auto online_params = online.named_parameters(/*recurse=*/true);
  if (target_params.size() != online_params.size())
    throw std::invalid_argument("polyak_update: target has " +
                                std::to_string(target_params.size()) + " parameters, online has " +
                                std::to_string(online_params.size()));
  for (const auto& item : online_params) {
    const torch::Tensor* destination = target_params.find(item.key());
    if (destination == nullptr)
      throw std::invalid_argument("polyak_update: target has no parameter '" + item.key() + "'");
    if (!destination->sizes().equals(item.value().sizes()))
      throw std::invalid_argument("polyak_update: parameter '" + item.key() + "' is " +
                                  shape_text(*destination) + " in target, " +
                                  shape_text(item.value()) + " in online");
  }
  for (const auto& item : online_params) {
    // lerp_: target + tau * (online - target) = (1 - tau) target + tau online, in place.
    torch::Tensor destination = *target_params.find(item.key());
    destination.lerp_(item.value(), tau);
  }
  const auto target_buffers = target.named_buffers(/*recurse=*/true);
  for (const auto& item : online.named_buffers(/*recurse=*/true)) {
    const torch::Tensor* destination = target_buffers.find(item.key());
    if (destination == nullptr)
      throw std::invalid_argument("polyak_update: target has no buffer '" + item.key() + "'");
    torch::Tensor(*destination).copy_(item.value());
  }
}

int64_t parameter_count(const torch::nn::Module& module) {
  int64_t count = 0;
  for (const auto& p : module.parameters(/*recurse=*/true)) count += p.numel();
  return count;
}

void set_requires_grad(torch::nn::Module& module, bool requires_grad) {
  for (auto& p : module.parameters(/*recurse=*/true)) p.set_requires_grad(requires_grad);
}

FrozenParameters::FrozenParameters(torch::nn::Module& module) {
  for (auto& p : module.parameters(/*recurse=*/true))
    if (p.requires_grad()) {
      p.set_requires_grad(false);
      frozen_.push_back(p);
    }
}

FrozenParameters::~FrozenParameters() {
  for (auto& p : frozen_) p.set_requires_grad(true);
}

void ConvCompute::validate() const {
  if (dtype != torch::kFloat32 && dtype != torch::kBFloat16)
    throw std::invalid_argument(std::string("ConvCompute: dtype must be float32 or bfloat16, got ") +
                                c10::toString(dtype));
}

namespace {

// `t` in compute.dtype; undefined stays undefined, and float32 mode leaves any dtype alone.
torch::Tensor operand(const torch::Tensor& t, const ConvCompute& compute) {
  return t.defined() && compute.low_precision() ? t.to(torch::kBFloat16) : t;
}

}  // namespace

torch::Tensor conv_input(const torch::Tensor& x, const ConvCompute& compute) {
  return operand(x, compute).contiguous(compute.memory_format());
}

torch::Tensor conv2d(const torch::nn::Conv2dImpl& conv, const torch::Tensor& x, const ConvCompute& compute) {
  const auto& o = conv.options;
  if (!c10::get_if<torch::ExpandingArray<2>>(&o.padding()) || !c10::get_if<torch::enumtype::kZeros>(&o.padding_mode()))
    throw std::invalid_argument("conv2d: ConvCompute takes convolutions with integer zero padding only");
  const auto& padding = c10::get<torch::ExpandingArray<2>>(o.padding());
  return torch::conv2d(conv_input(x, compute), operand(conv.weight, compute), operand(conv.bias, compute), o.stride(),
                       padding, o.dilation(), o.groups());
}

torch::Tensor linear(const torch::nn::LinearImpl& linear, const torch::Tensor& x, const ConvCompute& compute) {
  return widen(torch::linear(operand(x, compute), operand(linear.weight, compute), operand(linear.bias, compute)));
}

torch::Tensor widen(const torch::Tensor& x) {
  return x.scalar_type() == torch::kBFloat16 ? x.to(torch::kFloat32) : x;
}

}  // namespace qwm::models
