#pragma once
// TD-MPC2's networks (Hansen et al. 2024; docs/models.md, "TD-MPC2"): an implicit world model in a
// latent space that is never decoded back to observations.
//   encoder  z = SimNorm(LN(MLP(s)))             the latent state, groups of simnorm_group on the simplex
//   dynamics z' = SimNorm(LN(MLP([z, a])))
//   reward   MLP([z, a]) -> two-hot logits        (its scalar: TwoHot::decode)
//   Q        q_heads MLPs [z, a] -> two-hot logits, stacked weights; a Polyak target copy
//   prior    MLP(z) -> mean, log std of a tanh-squashed Gaussian
// Every hidden layer is Linear -> LayerNorm -> Mish. Weights start as TD-MPC2's: N(0, 0.02), biases
// zero, and the last layer of the reward and of every Q head zero (so both start at exactly 0).
#include <ATen/core/Generator.h>
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include <cstdint>

#include "models/mlp.h"
#include "models/stacked_mlp.h"
#include "models/two_hot.h"

namespace qwm::models {

struct TdMpc2ModelOptions {
  int64_t state_dim = 0;       // required (> 0): from the task
  int64_t action_dim = 0;      // required (> 0)
  int64_t latent_dim = 512;    // TD-MPC2's 5M-parameter model
  int64_t encoder_dim = 256;   // the encoder's hidden width
  int64_t encoder_layers = 2;  // counting the output layer: encoder_layers - 1 hidden layers (at least 1)
  int64_t mlp_dim = 512;       // hidden width of dynamics, reward, Q and prior (2 hidden layers each)
  int64_t simnorm_group = 8;
  int64_t q_heads = 5;
  TwoHot two_hot;              // 101 bins over [-10, 10] in symlog space
  double log_std_min = -10;    // the prior's log std: log_std_min + (max - min) (tanh(x) + 1) / 2
  double log_std_max = 2;
  // Throws std::invalid_argument naming the bad field.
  void validate() const;
};

// n draws of the prior per latent state.
struct PriorSample {
  torch::Tensor actions;         // [..., A] in (-1, 1)
  torch::Tensor mean;            // [..., A]: tanh of the Gaussian's mean (the deterministic action)
  torch::Tensor scaled_entropy;  // [...]: -A * log N(u; mean, std), TD-MPC2's entropy term
};

class TdMpc2ModelImpl : public torch::nn::Cloneable<TdMpc2ModelImpl> {
 public:
  explicit TdMpc2ModelImpl(TdMpc2ModelOptions options);
  void reset() override;

  torch::Tensor encode(const torch::Tensor& obs);                               // [..., S] -> [..., L]
  torch::Tensor next(const torch::Tensor& z, const torch::Tensor& a);            // -> [..., L]
  torch::Tensor reward_logits(const torch::Tensor& z, const torch::Tensor& a);   // -> [..., bins]
  // Every head (online, or the target copy): z [..., L], a [..., A] -> [E, ..., bins].
  torch::Tensor q_logits(const torch::Tensor& z, const torch::Tensor& a, bool target = false);
  // Decoded Q of two heads drawn at random (TD-MPC2's "avg" and "min" return types): [...].
  torch::Tensor q_of_random_pair(const torch::Tensor& z, const torch::Tensor& a, bool target, bool take_min,
                                 at::Generator& generator);
  // One reparameterised draw per latent state: z [..., L].
  PriorSample prior(const torch::Tensor& z, at::Generator& generator);
  // target Q <- (1 - tau) target Q + tau Q.
  void update_target_q(double tau);

  // Parameter groups for the optimisers: the encoder; dynamics, reward and Q; the prior.
  std::vector<torch::Tensor> encoder_parameters() const;
  std::vector<torch::Tensor> model_parameters() const;
  std::vector<torch::Tensor> prior_parameters() const { return prior_->parameters(); }

  const TdMpc2ModelOptions& options() const { return options_; }
  const TwoHot& two_hot() const { return options_.two_hot; }

 private:
  torch::Tensor latent(MLP& net, torch::nn::LayerNorm& norm, const torch::Tensor& x);

  TdMpc2ModelOptions options_;
  MLP encoder_{nullptr}, dynamics_{nullptr}, reward_{nullptr}, prior_{nullptr};
  torch::nn::LayerNorm encoder_norm_{nullptr}, dynamics_norm_{nullptr};
  StackedMLP q_{nullptr}, target_q_{nullptr};
};
TORCH_MODULE(TdMpc2Model);

}  // namespace qwm::models
