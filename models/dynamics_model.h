#pragma once
// The state-based world model: a residual MLP s' = s + f(s, a). Inputs (s, a) and the delta
// s' - s are normalised with dataset statistics held in registered buffers (so they travel with
// the checkpoint). Variants, all from DynamicsModelOptions:
//   - deterministic (ensemble_size 1, gaussian false): f predicts the normalised delta;
//   - Gaussian head (gaussian true): f predicts mean and log-std of the normalised delta;
//   - ensemble of M members (ensemble_size M, stacked weights): sample k uses member k % M.
// predict() is the mean prediction; sample() draws K next states (K > 1 is meaningful for the
// stochastic variants, a deterministic model returns K copies).
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <vector>

#include "models/activation.h"
#include "models/random.h"
#include "models/stacked_mlp.h"

namespace qwm::models {

struct DynamicsModelOptions {
  int64_t state_dim = 0;    // required (> 0)
  int64_t action_dim = 0;   // required (> 0)
  std::vector<int64_t> hidden_sizes{256, 256, 256};
  bool layer_norm = false;
  Activation activation = Activation::ReLU;
  int64_t ensemble_size = 1;
  bool gaussian = false;
  double log_std_min = -10.0;    // soft bounds of the Gaussian head's log-std (normalised space)
  double log_std_max = 0.5;
  double min_std = 1e-4;         // floor for the normalisation stds (constant dimensions)

  void validate() const;
};
void to_json(nlohmann::json& json, const DynamicsModelOptions& options);
void from_json(const nlohmann::json& json, DynamicsModelOptions& options);

class DynamicsModelImpl : public torch::nn::Cloneable<DynamicsModelImpl> {
 public:
  static constexpr const char* kKind = "DynamicsModel";

  explicit DynamicsModelImpl(DynamicsModelOptions options);
  void reset() override;

  // Statistics of s, a and delta = s' - s (each [S] or [A]); stds are floored at min_std.
  void set_normalization(const torch::Tensor& s_mean, const torch::Tensor& s_std,
                         const torch::Tensor& a_mean, const torch::Tensor& a_std,
                         const torch::Tensor& delta_mean, const torch::Tensor& delta_std);
  // The same from transitions s [N, S], a [N, A], s_next [N, S].
  void set_normalization_from_transitions(const torch::Tensor& s, const torch::Tensor& a,
                                          const torch::Tensor& s_next);

  // Mean next state: s [B, S], a [B, A] -> [B, S] (the ensemble's average of member means).
  torch::Tensor predict(const torch::Tensor& s, const torch::Tensor& a);
  // K next states: [B, K, S]; sample k comes from member k % M (plus Gaussian noise if gaussian).
  torch::Tensor sample(const torch::Tensor& s, const torch::Tensor& a, int64_t k,
                       const OptionalGenerator& generator = c10::nullopt);
  // Mean next state of every member: [M, B, S].
  torch::Tensor predict_members(const torch::Tensor& s, const torch::Tensor& a);
  bool is_deterministic() const { return options_.ensemble_size == 1 && !options_.gaussian; }

  // Mixed precision of the network's matrix multiplies (config compute.dtype; docs/performance.md,
  // "bfloat16 world model in the search"): with kBFloat16, every call that builds no autograd
  // graph (the search's predict / sample under NoGrad or InferenceMode) multiplies bf16 copies of
  // the weights, remade once per change of them, with bf16 activations; float32 accumulation,
  // normalisation, head, output and parameters (StackedMLPImpl::set_compute_dtype). loss() under
  // autograd (train-wm) stays float32. kFloat32 (the default) is the float32 path unchanged.
  void set_compute_dtype(c10::ScalarType dtype) { network_->set_compute_dtype(dtype); }
  c10::ScalarType compute_dtype() const { return network_->compute_dtype(); }

  // Training loss on transitions: MSE of the normalised delta (deterministic) or the Gaussian
  // negative log-likelihood of it (gaussian), averaged over members, batch and dimensions.
  torch::Tensor loss(const torch::Tensor& s, const torch::Tensor& a, const torch::Tensor& s_next);

  const DynamicsModelOptions& options() const { return options_; }
  // The normalisation buffers, for inspection.
  torch::Tensor s_mean() const { return s_mean_; }
  torch::Tensor s_std() const { return s_std_; }
  torch::Tensor a_mean() const { return a_mean_; }
  torch::Tensor a_std() const { return a_std_; }
  torch::Tensor delta_mean() const { return delta_mean_; }
  torch::Tensor delta_std() const { return delta_std_; }

 private:
  // Normalised delta mean and log-std (undefined when deterministic) of every member: [M, B, S].
  std::pair<torch::Tensor, torch::Tensor> heads(const torch::Tensor& s, const torch::Tensor& a);

  DynamicsModelOptions options_;
  StackedMLP network_{nullptr};
  torch::Tensor s_mean_, s_std_, a_mean_, a_std_, delta_mean_, delta_std_;
};
TORCH_MODULE(DynamicsModel);

}  // namespace qwm::models
