#pragma once
// E independent MLPs stored as stacked weights: weight_l [E, in, out], bias_l [E, 1, out] and, with
// layer_norm, a per-member LayerNorm (gain/shift [E, 1, out]). One baddbmm per layer evaluates all
// members at once. The building block of CriticEnsemble and of the ensemble DynamicsModel.
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <vector>

#include "models/activation.h"
#include "models/mlp.h"

namespace qwm::models {

struct StackedMLPOptions {
  int64_t ensemble_size = 10;
  int64_t input_dim = 0;                            // required (> 0)
  std::vector<int64_t> hidden_sizes{256, 256, 256};
  int64_t output_dim = 1;
  bool layer_norm = true;
  Activation activation = Activation::ReLU;

  void validate() const;
  // The options of one member as a plain MLP.
  MLPOptions member_options() const;
};
void to_json(nlohmann::json& json, const StackedMLPOptions& options);
void from_json(const nlohmann::json& json, StackedMLPOptions& options);

class StackedMLPImpl : public torch::nn::Cloneable<StackedMLPImpl> {
 public:
  static constexpr const char* kKind = "StackedMLP";

  explicit StackedMLPImpl(StackedMLPOptions options);
  void reset() override;

  // x: [B, in] (every member sees the same batch) or [E, B, in] (member e sees x[e]).
  // Returns [E, B, out].
  torch::Tensor forward(const torch::Tensor& x);
  // Only the members listed in `members` (int64 indices, length M, repeats allowed):
  // x [B, in] or [M, B, in] -> [M, B, out]. Cheaper than forward() + index_select.
  torch::Tensor forward_members(const torch::Tensor& x, const torch::Tensor& members);

  // Copies of member e as a plain MLP / overwrite member e from an MLP of member_options() shape.
  MLP member(int64_t e) const;
  void set_member(int64_t e, const MLP& mlp);

  const StackedMLPOptions& options() const { return options_; }
  int64_t ensemble_size() const { return options_.ensemble_size; }

 private:
  torch::Tensor run(torch::Tensor x, const std::vector<torch::Tensor>& weights,
                    const std::vector<torch::Tensor>& biases,
                    const std::vector<torch::Tensor>& gains,
                    const std::vector<torch::Tensor>& shifts) const;

  StackedMLPOptions options_;
  std::vector<torch::Tensor> weights_, biases_;   // per layer, hidden layers then output
  std::vector<torch::Tensor> gains_, shifts_;     // per hidden layer when layer_norm
};
TORCH_MODULE(StackedMLP);

}  // namespace qwm::models
