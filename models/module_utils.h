#pragma once
// Helpers shared by every module: deep copies, Polyak/EMA averaging, parameter counts, and how
// the convolutional networks compute (ConvCompute).
#include <torch/nn/module.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>

#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace qwm::models {

// target <- (1 - tau) * target + tau * online, for every parameter (under NoGradGuard); buffers
// are copied from online. Both modules must have the same parameter names and shapes (else
// std::invalid_argument naming the first difference). tau in [0, 1].
void polyak_update(torch::nn::Module& target, const torch::nn::Module& online, double tau);

// A real deep copy (fresh storage for every parameter and buffer) of a module holder whose Impl
// derives from torch::nn::Cloneable, e.g. `auto copy = deep_copy(critic);`.
template <class Holder>
Holder deep_copy(const Holder& module) {
  using Impl = typename Holder::ContainedType;
  auto copy = std::dynamic_pointer_cast<Impl>(module->clone());
  if (!copy) throw std::logic_error("deep_copy: clone() returned a module of another type");
  return Holder(copy);
}

// Number of scalar parameters (trainable or not).
int64_t parameter_count(const torch::nn::Module& module);

// Sets requires_grad on every parameter (e.g. false for target networks and frozen models).
void set_requires_grad(torch::nn::Module& module, bool requires_grad);

// requires_grad off on the module's trainable parameters while it lives, back on after: a loss
// through the module that only its inputs learn from (an actor's Q objective through the critic)
// then skips the module's weight gradients, which nothing would use.
class FrozenParameters {
 public:
  explicit FrozenParameters(torch::nn::Module& module);
  ~FrozenParameters();
  FrozenParameters(const FrozenParameters&) = delete;
  FrozenParameters& operator=(const FrozenParameters&) = delete;

 private:
  std::vector<torch::Tensor> frozen_;
};

// How the pixel networks (PixelEncoder, FrameAutoencoder, VideoWorldModel) run their
// convolutions (docs/performance.md, "Pixel networks: channels-last and bfloat16"). A runtime
// choice, never written to a checkpoint: the parameters stay float32 in every mode.
//   dtype kBFloat16: the convolutions (and the pixel encoder's Linear) take bf16 copies of their
//     input, weight and bias, made per call so that autograd carries the gradients back to the
//     float32 parameters; oneDNN accumulates in float32 and rounds the output to bf16. Norms,
//     SiLU, sigmoid, residual sums and losses stay float32.
//   channels_last: activations in NHWC (oneDNN's native layout; in LibTorch 1.13 the float32 NCHW
//     convolution backward takes a slow path, ~10x). Weights keep their layout.
struct ConvCompute {
  c10::ScalarType dtype = c10::ScalarType::Float;  // kFloat32 | kBFloat16 (config compute.dtype)
  bool channels_last = true;                       // config compute.channels_last
  void validate() const;                           // std::invalid_argument on another dtype
  bool low_precision() const { return dtype == c10::ScalarType::BFloat16; }
  at::MemoryFormat memory_format() const {
    return channels_last ? at::MemoryFormat::ChannelsLast : at::MemoryFormat::Contiguous;
  }
};

// x [B, C, H, W] in compute.dtype and memory format (a float input of another float dtype, e.g.
// double in tests, keeps its dtype in float32 mode).
torch::Tensor conv_input(const torch::Tensor& x, const ConvCompute& compute);
// conv->forward(x) under `compute`: the result is in compute.dtype and layout. Zero padding only.
torch::Tensor conv2d(const torch::nn::Conv2dImpl& conv, const torch::Tensor& x, const ConvCompute& compute);
// linear->forward(x) with operands in compute.dtype; the result is float32 (widened).
torch::Tensor linear(const torch::nn::LinearImpl& linear, const torch::Tensor& x, const ConvCompute& compute);
// A bfloat16 x widened to float32; any other x unchanged.
torch::Tensor widen(const torch::Tensor& x);

}  // namespace qwm::models
