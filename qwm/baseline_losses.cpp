#include "qwm/baseline_losses.h"

#include <torch/torch.h>

namespace qwm {

torch::Tensor expectile_loss(const torch::Tensor& diff, double expectile) {
  const auto weight = torch::where(diff >= 0, torch::full_like(diff, expectile), torch::full_like(diff, 1 - expectile));
  return (weight * diff.pow(2)).mean();
}

FqlPolicyLoss fql_policy_loss(const torch::Tensor& actions, const torch::Tensor& flow_actions,
                              const torch::Tensor& q, double alpha, bool normalize_q) {
  FqlPolicyLoss loss;
  loss.distill = (actions - flow_actions.detach()).pow(2).mean();
  loss.q_term = -q.mean();
  if (normalize_q) loss.q_term = loss.q_term / q.detach().abs().mean().clamp_min(1e-6);
  loss.total = alpha * loss.distill + loss.q_term;
  return loss;
}

torch::Tensor advantage_weights(const torch::Tensor& advantage, double beta, double max_weight) {
  return (advantage.detach() / beta).exp().clamp_max(max_weight);
}

}  // namespace qwm
