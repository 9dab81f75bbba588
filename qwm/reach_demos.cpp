#include "qwm/reach_demos.h"

#include <torch/torch.h>

#include "envs/tasks/reach1d.h"

namespace qwm {

DemoData reach_expert_demos(int episodes, uint64_t seed, int horizon) {
  envs::ReachEnv env(horizon);
  std::vector<float> obs, actions, rewards, next_obs, terminals;
  DemoData demos;
  int64_t row = 0;
  for (int e = 0; e < episodes; ++e) {
    auto o = env.reset(seed + static_cast<uint64_t>(e));
    const int64_t start = row;
    for (;;) {
      const auto a = envs::ReachEnv::expert_action(o);
      const auto step = env.step(a);
      for (double v : o.at("state")) obs.push_back(static_cast<float>(v));
      for (double v : step.obs.at("state")) next_obs.push_back(static_cast<float>(v));
      actions.push_back(static_cast<float>(a[0]));
      rewards.push_back(static_cast<float>(step.reward));
      terminals.push_back(step.terminated ? 1.f : 0.f);
      ++row;
      o = step.obs;
      if (step.terminated || step.truncated) break;
    }
    demos.episode_starts.push_back(start);
    demos.episode_lengths.push_back(row - start);
    demos.demo_names.push_back("demo_" + std::to_string(e));
  }
  demos.transitions = {torch::tensor(obs).reshape({row, 2}), torch::tensor(actions).reshape({row, 1}),
                       torch::tensor(rewards), torch::tensor(next_obs).reshape({row, 2}), torch::tensor(terminals)};
  return demos;
}

}  // namespace qwm
