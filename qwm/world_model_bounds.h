#pragma once
// The two diagnostic world models of world_model.kind (docs/search.md "Bounds: identity and
// simulator world models"): `identity` (s' = s: the look-ahead learns nothing about the action) and
// `simulator` (the oracle: the task's own MuJoCo physics, stepped from each node's full simulator
// state). Between them they bound what the learned model's look-ahead can give with a given critic.
#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "envs/env.h"
#include "search/interfaces.h"

namespace qwm {

// s' = s for every member of the state, k copies. Also what a search at depth 0 is given when no
// world model is configured (depth 0 never steps it).
class IdentityWorldModel : public search::WorldModel {
 public:
  search::State step(const search::State& states, const torch::Tensor& actions, int64_t k,
                     at::Generator& generator) override;
  bool is_deterministic() const override { return true; }
};

// An env's full simulator state as the oracle carries it (search State member 1): get_state()
// (Robomimic's [time, qpos, qvel]) followed by get_hidden_state().
std::vector<double> simulator_state(const envs::Env& env);
// simulator_state of each env, as rows [M, F] float64.
torch::Tensor simulator_states(const std::vector<const envs::Env*>& envs);
// Puts `env` (of the row's task, in an episode) in the state of a simulator_state row, whose
// sizes are fixed per task: state_size = env.get_state().size(), width = simulator_state(env).size().
void restore_simulator_state(envs::Env& env, const double* row, int64_t state_size, int64_t width);

// The oracle. Its states have two members: 0 the state vectors the policy sees [B, S] (obs_keys
// concatenated, float32), 1 the simulator states [B, F] float64. Each row is restored into the
// oracle's own env (set_state, set_hidden_state), stepped with its action, and read back: the next
// state vector and simulator state. A NaN action gives a NaN state vector (so the critic's NaN
// ranks it last, docs/search.md "Behaviour on NaN") and leaves the simulator state as it was.
class SimulatorWorldModel : public search::WorldModel {
 public:
  // env: from the run's own factory (same task, horizon and reward), used only by this model.
  SimulatorWorldModel(std::unique_ptr<envs::Env> env, std::vector<std::string> obs_keys);
  search::State step(const search::State& states, const torch::Tensor& actions, int64_t k,
                     at::Generator& generator) override;
  bool is_deterministic() const override { return true; }
  int64_t rows_stepped() const { return rows_stepped_; }
  int64_t state_dim() const { return observation_size_; }

 private:
  void check(const search::State& states, const torch::Tensor& actions) const;  // one-line errors
  void restore(const double* row);
  void step_row(const double* row, const double* action, float* next_state, double* next_simulator_state);

  std::unique_ptr<envs::Env> env_;
  std::vector<std::string> obs_keys_;
  int64_t state_size_ = 0;  // get_state().size(): where the hidden state starts in a row
  int64_t width_ = 0;       // the whole row: get_state() and get_hidden_state()
  int64_t observation_size_ = 0;
  bool episode_over_ = true;  // Env::step throws after an episode's end: reset before the next row
  int64_t rows_stepped_ = 0;
};

// The agent's sampler and critic on the oracle's states: they see the state vector (member 0)
// alone, as the state-task adapters (search/adapters.h) expect.
class StateVectorSampler : public search::ActionSampler {
 public:
  explicit StateVectorSampler(search::ActionSampler& inner) : inner_(inner) {}
  torch::Tensor sample(const search::State& states, int64_t n, at::Generator& generator) override {
    return inner_.sample(search::State(states[0]), n, generator);
  }

 private:
  search::ActionSampler& inner_;
};

class StateVectorCritic : public search::Critic {
 public:
  explicit StateVectorCritic(search::Critic& inner) : inner_(inner) {}
  torch::Tensor q(const search::State& states, const torch::Tensor& actions) override {
    return inner_.q(search::State(states[0]), actions);
  }
  Estimate q_with_spread(const search::State& states, const torch::Tensor& actions) override {
    return inner_.q_with_spread(search::State(states[0]), actions);
  }
  bool reads_actions() const override { return inner_.reads_actions(); }

 private:
  search::Critic& inner_;
};

}  // namespace qwm
