#pragma once
// Fixed training windows for the agents that learn from them (tdmpc2, ezv2): n windows of H steps
// of the toy system s' = s + 0.2 [a, 0, ...] (state size `state_dim`), reward 1 where s'_0 > 0, no
// terminals, time-major (rows [t n, (t + 1) n) are step t); and a named metric of an update.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <string>
#include <vector>

#include "qwm/agent.h"

namespace qwm::test_util {

inline Batch toy_windows(int64_t n, int64_t H, int64_t state_dim, int64_t action_dim) {
  torch::manual_seed(0);
  auto s = torch::randn({n, state_dim});
  std::vector<Batch> steps;
  for (int64_t t = 0; t < H; ++t) {
    const auto a = torch::tanh(torch::randn({n, action_dim}));
    const auto next = s + 0.2 * torch::cat({a, torch::zeros({n, state_dim - action_dim})}, 1);
    steps.push_back({s, a, (next.select(1, 0) > 0).to(torch::kFloat32), next, torch::zeros({n})});
    s = next;
  }
  return Batch::cat(steps);
}

inline double metric(const Metrics& metrics, const std::string& name) {
  for (const auto& [key, value] : metrics)
    if (key == name) return value;
  ADD_FAILURE() << "no metric " << name;
  return 0;
}

}  // namespace qwm::test_util
