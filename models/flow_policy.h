#pragma once
// EXPO's base policy as a flow-matching model (as in FQL): x_t = (1 - t) x0 + t x1 with x0 ~ N(0, I)
// and x1 a data action, velocity target x1 - x0, t ~ U(0, 1). The velocity field v(s, x_t, t) is a
// residual MLP on [s, x_t, time embedding]; the time embedding is learnable Fourier features
// [cos(2 pi t w), sin(2 pi t w)] followed by a small swish MLP. Sampling integrates dx/dt = v with
// `sampling_steps` Euler steps from noise at t = 0 to t = 1, then clips to [-1, 1] (or after every
// step with clip_each_step).
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <vector>

#include "models/activation.h"
#include "models/mlp.h"
#include "models/module_utils.h"
#include "models/random.h"

namespace qwm::models {

struct FlowPolicyOptions {
  int64_t state_dim = 0;              // required (> 0)
  int64_t action_dim = 0;             // required (> 0)
  int64_t time_embedding_dim = 128;   // Fourier features (even)
  double fourier_init_std = 0.2;      // std of the initial learnable frequencies (IDQL)
  int64_t blocks = 3;                 // residual blocks
  int64_t width = 256;
  // Hidden width of a block's inner Linear = width * block_expansion. The design says "width 256";
  // EXPO/IDQL's MLPResNet uses 4 (4x the cost): set it to 4 to match their code.
  int64_t block_expansion = 1;
  bool layer_norm = true;
  Activation activation = Activation::SiLU;   // swish
  int64_t sampling_steps = 10;                // Euler steps
  double action_clip = 1.0;                   // samples are clipped to [-action_clip, action_clip]
  bool clip_each_step = false;                // clip after every Euler step, not only the last (QSM)

  void validate() const;
};
void to_json(nlohmann::json& json, const FlowPolicyOptions& options);
void from_json(const nlohmann::json& json, FlowPolicyOptions& options);

class FlowPolicy;

class FlowPolicyImpl : public torch::nn::Cloneable<FlowPolicyImpl> {
 public:
  static constexpr const char* kKind = "FlowPolicy";

  explicit FlowPolicyImpl(FlowPolicyOptions options);
  void reset() override;

  // The velocity field: s [N, S], x_t [N, A], t [N] or [N, 1] -> v [N, A].
  torch::Tensor velocity(const torch::Tensor& s, const torch::Tensor& x_t, const torch::Tensor& t);
  // Flow-matching behaviour-cloning loss on a batch (s [B, S], a [B, A]): a scalar, the mean
  // squared velocity error. With `weights` [B] (no gradient) each row's mean error is weighted:
  // mean_i w_i |v_i - (a_i - x0_i)|^2 / A (advantage-weighted regression; weights 1 = plain BC).
  torch::Tensor bc_loss(const torch::Tensor& s, const torch::Tensor& a,
                        const OptionalGenerator& generator = c10::nullopt,
                        const torch::Tensor& weights = {});
  // n samples per state: s [B, S] -> actions [B, n, A] in [-action_clip, action_clip].
  torch::Tensor sample(const torch::Tensor& s, int64_t n,
                       const OptionalGenerator& generator = c10::nullopt);
  // Deterministic given the noise: s [B, S], noise [B, n, A] -> actions [B, n, A].
  torch::Tensor sample_from_noise(const torch::Tensor& s, const torch::Tensor& noise);

  // A deep copy (fresh storage, requires_grad off): the EMA policy.
  FlowPolicy clone_ema() const;

  const FlowPolicyOptions& options() const { return options_; }

 private:
  torch::Tensor time_embedding(const torch::Tensor& t);   // [N] -> [N, time_embedding_dim]
  // Residual blocks, final activation and output layer, after the input layer: [N, width] -> [N, A].
  torch::Tensor residual_trunk(torch::Tensor h);

  FlowPolicyOptions options_;
  torch::Tensor fourier_frequencies_;            // [time_embedding_dim / 2], learnable
  MLP time_mlp_{nullptr};                        // Fourier features -> time_embedding_dim
  torch::nn::Linear input_{nullptr};             // [s, x_t, emb] -> width
  std::vector<torch::nn::LayerNorm> block_norms_;
  std::vector<torch::nn::Linear> block_in_, block_out_;
  torch::nn::Linear output_{nullptr};            // width -> action_dim
};
TORCH_MODULE(FlowPolicy);

// ema <- (1 - rate) * ema + rate * online (EXPO: rate 0.001 after every base-policy update).
void ema_update(FlowPolicy& ema, const FlowPolicy& online, double rate = 0.001);

}  // namespace qwm::models
