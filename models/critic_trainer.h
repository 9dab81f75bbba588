#pragma once
// The critic's TD-regression step, lean (docs/performance.md, "Critic update"): every member of a
// CriticEnsemble regresses towards one target (MSE over E x B), with the stacked MLP's backward
// written by hand (StackedMLP::backward; autograd for activations other than ReLU and for inputs
// that require a gradient, which then reaches them as before), one Adam over
// a single flat buffer that holds every parameter, and Polyak averaging of the target network as
// one lerp over its own flat buffer. The arithmetic is torch::optim::Adam's and polyak_update's.
//
// The Adam state stays in a torch::optim::Adam (optimizer()), as views of the flat buffers, so
// checkpoints keep torch's format. Loading a checkpoint (or anything else that gives a parameter
// or a state tensor new storage) is noticed at the next step, which copies the values back into
// the flat buffers.
#include <torch/nn/pimpl.h>
#include <torch/optim/adam.h>

#include <cstdint>
#include <string>
#include <vector>

#include "models/critic_ensemble.h"

namespace qwm::models {

class CriticTrainer {
 public:
  // online and target: the same sizes (target = online->clone_target()); neither may be given
  // new parameters (reset()) afterwards. Plain Adam only (no weight decay, no AMSGrad).
  // compute_dtype (config compute.dtype): kFloat32, or kBFloat16 for mixed precision, which it sets
  // on both networks (StackedMLPImpl::set_compute_dtype; docs/performance.md, "bfloat16 critic
  // update"): the matrix multiplies of the update, of the target's and of every no-grad forward
  // in bf16, while the parameters, the gradients, Adam's state, the loss and Polyak stay float32.
  CriticTrainer(CriticEnsemble online, CriticEnsemble target, torch::optim::AdamOptions options,
                c10::ScalarType compute_dtype = c10::ScalarType::Float);

  struct Step {
    torch::Tensor loss;    // 0-dim, the MSE before the step
    torch::Tensor q_mean;  // 0-dim, the mean of Q over members and batch before the step
  };
  // s [B, S], a [B, A], q_target [B]: one gradient step of every member towards q_target, then
  // target <- (1 - tau) target + tau online.
  Step step(const torch::Tensor& s, const torch::Tensor& a, const torch::Tensor& q_target, double tau);

  // step() in its two halves. compute_gradients: the loss and its gradient, which lands in
  // gradients(), one tensor per online parameter in parameters() order. apply: one Adam step on
  // those gradients, then the Polyak update of the target.
  Step compute_gradients(const torch::Tensor& s, const torch::Tensor& a, const torch::Tensor& q_target);
  void apply(double tau);
  const std::vector<torch::Tensor>& gradients() const { return gradient_views_; }

  torch::optim::Adam& optimizer() { return optimizer_; }
  const torch::optim::Adam& optimizer() const { return optimizer_; }

 private:
  // Makes every parameter, gradient and Adam state tensor a view of its flat buffer again where it
  // is not (first use, a loaded checkpoint), copying the values in. Cheap when nothing moved.
  void bind();

  CriticEnsemble online_, target_;
  torch::optim::Adam optimizer_;
  std::vector<torch::Tensor> online_parameters_, target_parameters_;
  std::vector<std::string> state_keys_;  // torch::optim::Adam's key of each parameter's state
  std::vector<int64_t> offsets_;         // of each parameter in the flat buffers
  torch::Tensor online_flat_, target_flat_, gradient_flat_, exp_avg_flat_, exp_avg_sq_flat_, denominator_;
  std::vector<torch::Tensor> gradient_views_;
  int64_t adam_steps_ = 0;
};

}  // namespace qwm::models
