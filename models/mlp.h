#pragma once
// A plain multilayer perceptron: Linear -> [LayerNorm] -> activation for every hidden size, then a
// final Linear to output_dim. Accepts any leading batch dimensions: [..., input_dim] -> [...,
// output_dim].
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <vector>

#include "models/activation.h"

namespace qwm::models {

struct MLPOptions {
  int64_t input_dim = 0;                           // required (> 0)
  std::vector<int64_t> hidden_sizes{256, 256};     // RLPD's (256, 256); may be empty (linear map)
  int64_t output_dim = 1;
  bool layer_norm = false;                         // LayerNorm after every hidden Linear
  Activation activation = Activation::ReLU;

  // Throws std::invalid_argument naming the bad field.
  void validate() const;
};
void to_json(nlohmann::json& json, const MLPOptions& options);
// Missing keys keep their defaults; unknown keys throw std::invalid_argument. Validates.
void from_json(const nlohmann::json& json, MLPOptions& options);

class MLPImpl : public torch::nn::Cloneable<MLPImpl> {
 public:
  static constexpr const char* kKind = "MLP";

  explicit MLPImpl(MLPOptions options);
  void reset() override;

  // [..., input_dim] -> [..., output_dim].
  torch::Tensor forward(const torch::Tensor& x);

  const MLPOptions& options() const { return options_; }
  // The Linear / LayerNorm layers in order (norms empty when layer_norm is off): for weight copies.
  const std::vector<torch::nn::Linear>& linears() const { return linears_; }
  const std::vector<torch::nn::LayerNorm>& norms() const { return norms_; }

 private:
  MLPOptions options_;
  std::vector<torch::nn::Linear> linears_;    // hidden layers then the output layer
  std::vector<torch::nn::LayerNorm> norms_;   // one per hidden layer when layer_norm
};
TORCH_MODULE(MLP);

}  // namespace qwm::models
