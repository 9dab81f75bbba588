#pragma once
// The defining losses of the model-free baselines (docs/training.md "Baselines"), as plain tensor
// functions so that tests can check them against values worked out by hand.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>
#include <functional>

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

// QSM on a flow-matching policy. On the path x_t = (1 - t) x0 + t a the velocity v(s, x_t, t)
// implies the noise prediction eps_hat = x_t - t v (exact for this path), and QSM's loss (qam's
// agents/dcgql.py, which writes it on a DDPM's noise prediction) applies to it:
//   total = bc_weight * bc + score,  bc = mean (eps_hat - x0)^2 (= t^2 |v - (a - x0)|^2),
//   score = mean (eps_hat + beta grad_a Q(s, x_t))^2,
// on v, x_t, x0 and the critic's action gradient dq, all [B, A], t [B, 1]; gradient through v only.
struct QsmLoss {
  torch::Tensor total, bc, score;
};
QsmLoss qsm_loss(const torch::Tensor& velocity, const torch::Tensor& x_t, const torch::Tensor& t, const torch::Tensor& x0,
                 const torch::Tensor& dq, double beta, double bc_weight);

// QAM's adjoint matching on states s [B, S] with K = steps, h = 1 / K, t_i = i h,
// sigma_i = sqrt(2 (1 - t_i + h) / (t_i + h)) (qwm/qam.cpp has the steps in full):
//   x_{i+1} = x_i + h (2 fine(x_i, t_i) - x_i / (t_i + h)) + sqrt(h) sigma_i eps_i, i < K - 1,
//   x_K = x_{K-1} + h base(x_{K-1}, t_{K-1});
//   adj_K = -beta grad_a q(s, x_K),  adj_i = adj_{i+1} + h J_i^T adj_{i+1},
//   J_i = d/dx [2 base(x, t_i + h) - x / (t_i + h)] at x_i;
//   loss = mean_B sum_i |2 (fine - base)(x_i, t_i) / sigma_i + sigma_i adj_i|^2.
// Only `fine`'s parameters receive gradient. A velocity maps (s [N, S], x [N, A], t [N, 1]) to
// [N, A]; q maps (s [B, S], a [B, A]) to [B].
using VelocityField = std::function<torch::Tensor(const torch::Tensor& s, const torch::Tensor& x, const torch::Tensor& t)>;
using ActionValue = std::function<torch::Tensor(const torch::Tensor& s, const torch::Tensor& a)>;
torch::Tensor adjoint_matching_loss(const VelocityField& fine, const VelocityField& base, const ActionValue& q,
                                    const torch::Tensor& s, int64_t action_dim, int64_t steps, double beta,
                                    at::Generator& generator);

}  // namespace qwm
