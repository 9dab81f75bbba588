#pragma once
// The RLPD/SAC actor: an MLP maps s to (mean, log_std) of a diagonal Gaussian over the pre-squash
// action u; the action is tanh(u). log_std is state dependent and clamped to
// [log_std_min, log_std_max] (RLPD/jaxrl convention: [-20, 2]). Samples are reparameterised
// (gradients flow through them). Log-probabilities include the exact tanh Jacobian, in the stable
// form log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)).
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <vector>

#include "models/activation.h"
#include "models/mlp.h"
#include "models/random.h"

namespace qwm::models {

struct GaussianActorOptions {
  int64_t state_dim = 0;    // required (> 0)
  int64_t action_dim = 0;   // required (> 0)
  std::vector<int64_t> hidden_sizes{256, 256};
  bool layer_norm = false;
  Activation activation = Activation::ReLU;
  double log_std_min = -20.0;
  double log_std_max = 2.0;

  void validate() const;
};
void to_json(nlohmann::json& json, const GaussianActorOptions& options);
void from_json(const nlohmann::json& json, GaussianActorOptions& options);

struct GaussianParams {
  torch::Tensor mean;      // [..., A] (pre-squash)
  torch::Tensor log_std;   // [..., A], clamped
};

struct ActionSample {
  torch::Tensor actions;    // [B, n, A] in (-1, 1)
  torch::Tensor log_prob;   // [B, n], log density of the squashed action
};

// log N(u; mean, exp(log_std)) - log|d tanh(u)/du|, summed over the last dimension.
torch::Tensor tanh_gaussian_log_prob(const torch::Tensor& u, const torch::Tensor& mean,
                                     const torch::Tensor& log_std);
// log(1 - tanh(u)^2) computed stably as 2 (log 2 - u - softplus(-2u)), elementwise.
torch::Tensor log_tanh_jacobian(const torch::Tensor& u);

class GaussianActorImpl : public torch::nn::Cloneable<GaussianActorImpl> {
 public:
  static constexpr const char* kKind = "GaussianActor";

  explicit GaussianActorImpl(GaussianActorOptions options);
  void reset() override;

  // s [..., S] -> mean and clamped log_std, each [..., A].
  GaussianParams forward(const torch::Tensor& s);
  // n reparameterised samples per state: s [B, S] -> actions [B, n, A], log_prob [B, n].
  ActionSample sample(const torch::Tensor& s, int64_t n,
                      const OptionalGenerator& generator = c10::nullopt);
  // Log density of given actions: a [B, A] -> [B] or a [B, n, A] -> [B, n]. Actions are clamped
  // to (-1 + 1e-6, 1 - 1e-6) before atanh.
  torch::Tensor log_prob(const torch::Tensor& s, const torch::Tensor& a);
  // The deterministic action tanh(mean): [B, A].
  torch::Tensor mode(const torch::Tensor& s);

  const GaussianActorOptions& options() const { return options_; }
  MLPImpl& trunk() { return *trunk_; }  // for export (qwm/torchscript_export.h)

 private:
  GaussianActorOptions options_;
  MLP trunk_{nullptr};   // outputs [mean, raw log_std]
};
TORCH_MODULE(GaussianActor);

}  // namespace qwm::models
