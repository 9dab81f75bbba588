#pragma once
// The envs of a training run stepped in lockstep (train.num_envs): one batched act for all live
// envs per step, an episode per env, and episode seeds handed out in the order the episodes start,
// so a run is the same however its steps are timed (docs/training.md, "The training loop").
#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "envs/env.h"
#include "qwm/evaluator.h"  // EnvFactory

namespace qwm {

// One env step of one env, as the trainer stores and counts it.
struct CollectedStep {
  int env = 0;
  std::vector<float> state, action, next_state;  // the state the action was chosen at, and after
  double reward = 0;
  bool terminated = false, truncated = false, unstable = false;
  // The episode has succeeded at this step or an earlier one (under a dense reward the episode
  // goes on after its success, and a later step need not hold it).
  bool success = false;
  bool episode_over() const { return terminated || truncated || unstable; }
};

class Collector {
 public:
  // num_envs envs from make_env. The e-th episode started (counting on from first_episode) resets
  // with seed_base + e. Throws std::invalid_argument for num_envs < 1.
  Collector(const EnvFactory& make_env, int num_envs, std::vector<std::string> obs_keys, uint64_t seed_base,
            int64_t first_episode);

  int num_envs() const { return static_cast<int>(envs_.size()); }
  int64_t state_dim() const { return state_dim_; }
  int64_t action_dim() const { return action_dim_; }
  int64_t episodes_started() const { return next_episode_; }

  // The next episode started is the `episode`-th (a resumed run). Only while no env is live.
  void restart_seeds_at(int64_t episode);
  // Starts an episode on every env that is between episodes, in env order.
  void start_idle_envs();
  int live_envs() const;
  // The states of the live envs, in env order: [M, S] float32.
  torch::Tensor live_states() const;
  // The simulator state of each live env, in the same order: [M, F] float64 (simulator_state,
  // qwm/world_model_bounds.h), for world_model.kind = simulator.
  torch::Tensor live_simulator_states() const;
  // The episode number of each live env, in the same order.
  std::vector<int64_t> live_episodes() const;
  // Steps every live env with its row of actions [M, A] (rows in live_states' order). An env whose
  // episode ends stays idle until the next start_idle_envs().
  std::vector<CollectedStep> step(const torch::Tensor& actions);

 private:
  std::vector<std::unique_ptr<envs::Env>> envs_;
  std::vector<std::vector<float>> states_;  // the current state of each env
  std::vector<bool> live_;
  std::vector<bool> succeeded_;  // each env's episode has reached success
  std::vector<int64_t> episodes_;  // the episode each env plays (or last played)
  std::vector<std::string> obs_keys_;
  uint64_t seed_base_;
  int64_t next_episode_;
  int64_t state_dim_ = 0, action_dim_ = 0;
};

}  // namespace qwm
