#pragma once
// Helpers shared by every module: deep copies, Polyak/EMA averaging, parameter counts.
#include <torch/nn/module.h>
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

}  // namespace qwm::models
