#pragma once
// Random tensors drawn from an optional generator. A generator on another device than the
// requested tensor is honoured (the draw happens on the generator's device, then moves), so a CPU
// generator gives reproducible samples for CUDA modules too.
#include <ATen/core/Generator.h>
#include <c10/util/Optional.h>
#include <torch/types.h>

namespace qwm::models {

using OptionalGenerator = c10::optional<at::Generator>;

// N(0, 1) of the given shape, dtype and device.
torch::Tensor standard_normal(at::IntArrayRef shape, const torch::TensorOptions& options,
                              const OptionalGenerator& generator = c10::nullopt);
// U[0, 1) of the given shape, dtype and device.
torch::Tensor standard_uniform(at::IntArrayRef shape, const torch::TensorOptions& options,
                               const OptionalGenerator& generator = c10::nullopt);
// A random subset of k distinct indices of [0, n), as int64 on `device`.
torch::Tensor random_subset(int64_t n, int64_t k, const torch::Device& device,
                            const OptionalGenerator& generator = c10::nullopt);

}  // namespace qwm::models
