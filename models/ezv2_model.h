#pragma once
// EfficientZero V2's networks for state inputs (Wang et al. 2024; Shengjiewang-Jason/EfficientZeroV2
// ez_dmc_state.py; docs/models.md, "EfficientZero V2"), a latent model searched by the agent ezv2:
//   residual block  x + W2 ReLU(W1 LN(x))
//   representation  z = blocks(tanh(LN(W s)))
//   dynamics        z' = blocks(z + W2 ReLU(W1 LN([z, e(a)]))),  e(a) = ReLU(LN(W a))
//   reward          r(z') = MLP(LN(block(z'))) -> two-hot logits (read from the predicted next state)
//   value           V(z)  = MLP(LN(block(z))) -> two-hot logits
//   policy          MLP(LN(block(z))) -> mean 5 tanh(m / 5), std softplus(s + 1) + min_std of a
//                   tanh-squashed Gaussian
//   consistency     predict(project(z)): SimSiam's projection and prediction heads
// Hidden layers of the heads are Linear -> LayerNorm -> ReLU (EZ-V2 uses BatchNorm there). The last
// layers of the reward and policy heads start at zero, as EZ-V2's do.
#include <ATen/core/Generator.h>
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include <cstdint>

#include "models/mlp.h"
#include "models/two_hot.h"

namespace qwm::models {

struct EzV2ModelOptions {
  int64_t state_dim = 0;          // required (> 0): from the task
  int64_t action_dim = 0;         // required (> 0)
  int64_t latent_dim = 128;       // EZ-V2's DMC-state sizes
  int64_t block_dim = 256;        // hidden width of every residual block
  int64_t blocks = 2;             // residual blocks of the representation and of the dynamics
  int64_t action_embed_dim = 64;
  int64_t head_dim = 256;         // hidden width of the reward, value and policy heads (2 layers)
  int64_t projection_dim = 512;   // hidden width of the projection and prediction heads
  double min_std = 0.1;           // the policy's std floor
  TwoHot two_hot{51, -10, 10};    // the reward's and the value's bins, in symlog space
  // Throws std::invalid_argument naming the bad field.
  void validate() const;
};

class EzV2ResidualBlockImpl : public torch::nn::Cloneable<EzV2ResidualBlockImpl> {
 public:
  EzV2ResidualBlockImpl(int64_t dim, int64_t hidden);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x);

 private:
  int64_t dim_, hidden_;
  torch::nn::LayerNorm norm_{nullptr};
  torch::nn::Linear expand_{nullptr}, contract_{nullptr};
};
TORCH_MODULE(EzV2ResidualBlock);

// The policy at latent states z [..., L].
struct EzV2Policy {
  torch::Tensor mean;  // [..., A]: before the squash
  torch::Tensor std;   // [..., A]
  // n reparameterised draws: [..., n, A] in (-1, 1).
  torch::Tensor sample(int64_t n, at::Generator& generator) const;
  // log density of squashed actions [..., n, A] (clipped to +-0.999, as EZ-V2 does): [..., n].
  torch::Tensor log_prob(const torch::Tensor& actions) const;
};

class EzV2ModelImpl : public torch::nn::Cloneable<EzV2ModelImpl> {
 public:
  explicit EzV2ModelImpl(EzV2ModelOptions options);
  void reset() override;

  torch::Tensor represent(const torch::Tensor& obs);                          // [..., S] -> [..., L]
  torch::Tensor next(const torch::Tensor& z, const torch::Tensor& a);          // -> [..., L]
  torch::Tensor reward_logits(const torch::Tensor& next_z);                    // -> [..., bins]
  torch::Tensor value_logits(const torch::Tensor& z);                          // -> [..., bins]
  EzV2Policy policy(const torch::Tensor& z);
  torch::Tensor project(const torch::Tensor& z);                               // the consistency target side
  torch::Tensor predict(const torch::Tensor& projected);                       // the online side's extra head

  torch::Tensor reward(const torch::Tensor& next_z) { return options_.two_hot.decode(reward_logits(next_z)); }
  torch::Tensor value(const torch::Tensor& z) { return options_.two_hot.decode(value_logits(z)); }

  const EzV2ModelOptions& options() const { return options_; }
  const TwoHot& two_hot() const { return options_.two_hot; }

 private:
  torch::Tensor blocks(torch::nn::ModuleList& list, torch::Tensor x);

  EzV2ModelOptions options_;
  torch::nn::Linear represent_in_{nullptr}, action_in_{nullptr}, dynamics_in_{nullptr}, dynamics_out_{nullptr};
  torch::nn::LayerNorm represent_norm_{nullptr}, action_norm_{nullptr}, dynamics_norm_{nullptr};
  torch::nn::ModuleList represent_blocks_{nullptr}, dynamics_blocks_{nullptr};
  EzV2ResidualBlock reward_block_{nullptr}, value_block_{nullptr}, policy_block_{nullptr};
  torch::nn::LayerNorm reward_norm_{nullptr}, value_norm_{nullptr}, policy_norm_{nullptr};
  MLP reward_{nullptr}, value_{nullptr}, policy_{nullptr}, projection_{nullptr}, prediction_{nullptr};
  torch::nn::LayerNorm projection_norm_{nullptr};
};
TORCH_MODULE(EzV2Model);

}  // namespace qwm::models
