#include "qwm/baseline_losses.h"

#include <torch/torch.h>

#include <cmath>
#include <vector>

#include "models/random.h"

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

QsmLoss qsm_loss(const torch::Tensor& velocity, const torch::Tensor& x_t, const torch::Tensor& t, const torch::Tensor& x0,
                 const torch::Tensor& dq, double beta, double bc_weight) {
  const auto eps_hat = x_t.detach() - t.detach() * velocity;
  QsmLoss loss;
  loss.bc = (eps_hat - x0.detach()).pow(2).mean();
  loss.score = (eps_hat + beta * dq.detach()).pow(2).mean();
  loss.total = bc_weight * loss.bc + loss.score;
  return loss;
}

torch::Tensor adjoint_matching_loss(const VelocityField& fine, const VelocityField& base, const ActionValue& q,
                                    const torch::Tensor& s, int64_t action_dim, int64_t steps, double beta,
                                    at::Generator& generator) {
  const int64_t batch = s.size(0);
  const double h = 1.0 / static_cast<double>(steps);
  auto time = [&](int64_t i, double shift) { return torch::full({batch, 1}, i * h + shift, s.options()); };
  auto sigma = [&](int64_t i) { return std::sqrt(2.0 * (1.0 - i * h + h) / (i * h + h)); };
  // 1. The memoryless rollout of the fine-tuned velocity, its last step the base's ODE step.
  std::vector<torch::Tensor> xs;
  torch::Tensor x = models::standard_normal({batch, action_dim}, s.options(), generator);
  {
    torch::NoGradGuard no_grad;
    for (int64_t i = 0; i < steps; ++i) {
      xs.push_back(x);
      if (i + 1 < steps) {
        x = x + h * (2 * fine(s, x, time(i, 0)) - x / (i * h + h)) +
            std::sqrt(h) * sigma(i) * models::standard_normal(x.sizes(), x.options(), generator);
      } else {
        x = x + h * base(s, x, time(i, 0));
      }
    }
  }
  // 2. The lean adjoint, backwards through the base only.
  auto final_action = x.detach().requires_grad_(true);
  auto adjoint = -beta * torch::autograd::grad({q(s, final_action).sum()}, {final_action})[0];
  std::vector<torch::Tensor> adjoints(static_cast<size_t>(steps));
  for (int64_t i = steps - 1; i >= 0; --i) {
    auto xi = xs[static_cast<size_t>(i)].detach().requires_grad_(true);
    const auto drift = 2 * base(s, xi, time(i, h)) - xi / (i * h + h);
    adjoint = adjoint + h * torch::autograd::grad({drift}, {xi}, {adjoint})[0];
    adjoints[static_cast<size_t>(i)] = adjoint.detach();
  }
  // 3. The matching loss, all K steps in one batch [K * B, ...].
  std::vector<torch::Tensor> times, sigmas;
  for (int64_t i = 0; i < steps; ++i) {
    times.push_back(time(i, 0));
    sigmas.push_back(torch::full({batch, 1}, sigma(i), s.options()));
  }
  const auto all_s = s.repeat({steps, 1}), all_x = torch::cat(xs, 0);
  const auto all_t = torch::cat(times, 0), all_sigma = torch::cat(sigmas, 0);
  torch::Tensor base_velocity;
  {
    torch::NoGradGuard no_grad;
    base_velocity = base(all_s, all_x, all_t);
  }
  const auto residual = 2 * (fine(all_s, all_x, all_t) - base_velocity) / all_sigma + all_sigma * torch::cat(adjoints, 0);
  return residual.pow(2).sum() / static_cast<double>(batch);
}

}  // namespace qwm
