#include "models/random.h"

#include <torch/torch.h>

#include <stdexcept>
#include <string>

namespace qwm::models {

torch::Tensor standard_normal(at::IntArrayRef shape, const torch::TensorOptions& options,
                              const OptionalGenerator& generator) {
  if (!generator.has_value()) return torch::randn(shape, options);
  if (generator->device() == options.device()) return torch::randn(shape, generator, options);
  return torch::randn(shape, generator, options.device(generator->device())).to(options.device());
}

torch::Tensor standard_uniform(at::IntArrayRef shape, const torch::TensorOptions& options,
                               const OptionalGenerator& generator) {
  if (!generator.has_value()) return torch::rand(shape, options);
  if (generator->device() == options.device()) return torch::rand(shape, generator, options);
  return torch::rand(shape, generator, options.device(generator->device())).to(options.device());
}

torch::Tensor random_subset(int64_t n, int64_t k, const torch::Device& device,
                            const OptionalGenerator& generator) {
  if (k < 1 || k > n)
    throw std::invalid_argument("random_subset: k must be in [1, " + std::to_string(n) +
                                "], got " + std::to_string(k));
  const auto cpu_long = torch::TensorOptions().dtype(torch::kLong);
  torch::Tensor permutation;
  if (generator.has_value() && generator->device().is_cpu())
    permutation = torch::randperm(n, generator, cpu_long);
  else if (generator.has_value())
    permutation = torch::randperm(n, generator, cpu_long.device(generator->device())).cpu();
  else
    permutation = torch::randperm(n, cpu_long);
  return permutation.narrow(0, 0, k).to(device);
}

}  // namespace qwm::models
