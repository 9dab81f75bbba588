#pragma once
// EXPO's edit policy: a tanh-Gaussian on (s, a_base) whose output is scaled by beta and added to
// the base action: edited = clip(a_base + beta * tanh(u), -1, 1), u ~ N(mean(s, a_base),
// std(s, a_base)). The log-probability is that of the unclipped a_base + beta * tanh(u), i.e. it
// includes the beta scaling: log|d edited/du| = log beta + log(1 - tanh(u)^2) per dimension. The
// final clip only matters when a_base is within beta of the bound; it keeps |edited - a_base| <=
// beta for a_base in [-1, 1] (set clip_to_bounds = false to get the raw sum).
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <vector>

#include "models/activation.h"
#include "models/mlp.h"
#include "models/random.h"

namespace qwm::models {

struct EditPolicyOptions {
  int64_t state_dim = 0;    // required (> 0)
  int64_t action_dim = 0;   // required (> 0)
  std::vector<int64_t> hidden_sizes{256, 256};
  bool layer_norm = false;
  Activation activation = Activation::SiLU;   // EXPO uses swish in its policy nets
  double beta = 0.05;                          // Robomimic (0.1 to 0.15 in other EXPO runs)
  double log_std_min = -20.0;
  double log_std_max = 2.0;
  bool clip_to_bounds = true;

  void validate() const;
};
void to_json(nlohmann::json& json, const EditPolicyOptions& options);
void from_json(const nlohmann::json& json, EditPolicyOptions& options);

struct EditSample {
  torch::Tensor edited;     // same shape as a_base: [B, A] or [B, n, A]
  torch::Tensor log_prob;   // [B] or [B, n]
};

class EditPolicyImpl : public torch::nn::Cloneable<EditPolicyImpl> {
 public:
  static constexpr const char* kKind = "EditPolicy";

  explicit EditPolicyImpl(EditPolicyOptions options);
  void reset() override;

  // Mean and clamped log_std of u for s [B, S] and a_base [B, A] (or [B, n, A]: the state is
  // shared by the n base actions): each shaped like a_base.
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& s, const torch::Tensor& a_base);
  // A reparameterised edit of every base action.
  EditSample edit(const torch::Tensor& s, const torch::Tensor& a_base,
                  const OptionalGenerator& generator = c10::nullopt);
  // The deterministic edit clip(a_base + beta * tanh(mean)).
  torch::Tensor deterministic_edit(const torch::Tensor& s, const torch::Tensor& a_base);
  // Log density of a given (unclipped) edited action: u = atanh((edited - a_base) / beta).
  torch::Tensor log_prob(const torch::Tensor& s, const torch::Tensor& a_base,
                         const torch::Tensor& edited);

  const EditPolicyOptions& options() const { return options_; }
  MLPImpl& trunk() { return *trunk_; }  // for export (qwm/torchscript_export.h)

 private:
  EditPolicyOptions options_;
  MLP trunk_{nullptr};   // [s, a_base] -> [mean, raw log_std]
};
TORCH_MODULE(EditPolicy);

}  // namespace qwm::models
