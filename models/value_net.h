#pragma once
// A state-value network V(s) (an MLP with one output), for the search-with-V baseline.
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <vector>

#include "models/activation.h"
#include "models/mlp.h"

namespace qwm::models {

struct ValueNetOptions {
  int64_t state_dim = 0;   // required (> 0)
  std::vector<int64_t> hidden_sizes{256, 256, 256};
  bool layer_norm = true;
  Activation activation = Activation::ReLU;

  void validate() const;
};
void to_json(nlohmann::json& json, const ValueNetOptions& options);
void from_json(const nlohmann::json& json, ValueNetOptions& options);

class ValueNetImpl : public torch::nn::Cloneable<ValueNetImpl> {
 public:
  static constexpr const char* kKind = "ValueNet";

  explicit ValueNetImpl(ValueNetOptions options);
  void reset() override;

  // s [..., S] -> V [...] (e.g. [B, S] -> [B]).
  torch::Tensor forward(const torch::Tensor& s);

  const ValueNetOptions& options() const { return options_; }

 private:
  ValueNetOptions options_;
  MLP net_{nullptr};
};
TORCH_MODULE(ValueNet);

}  // namespace qwm::models
