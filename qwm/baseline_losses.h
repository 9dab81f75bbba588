#pragma once
// The defining losses of the model-free baselines (docs/training.md "Baselines"), as plain tensor
// functions so that tests can check them against values worked out by hand.
#include <torch/types.h>

namespace qwm {

// IQL's expectile regression (IDQL's and awr's V): mean_i |tau - 1(d_i < 0)| d_i^2, where
// d = target - prediction and tau = expectile (0.5: half the mean squared error).
torch::Tensor expectile_loss(const torch::Tensor& diff, double expectile);

// FQL's one-step policy loss on actions mu(s, z) [B, A], the flow's actions of the same noise
// [B, A] (no gradient) and Q(s, clip(mu)) [B]:
//   total = alpha * distill + q_term,  distill = mean (mu - flow)^2,  q_term = -mean Q / scale,
// scale = mean |Q| (no gradient) when normalize_q, else 1.
struct FqlPolicyLoss {
  torch::Tensor total, distill, q_term;
};
FqlPolicyLoss fql_policy_loss(const torch::Tensor& actions, const torch::Tensor& flow_actions,
                              const torch::Tensor& q, double alpha, bool normalize_q);

// AWR's regression weights: min(exp(advantage / beta), max_weight), without gradient.
torch::Tensor advantage_weights(const torch::Tensor& advantage, double beta, double max_weight);

}  // namespace qwm
