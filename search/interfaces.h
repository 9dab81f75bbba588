#pragma once
// The four ingredients of the search (docs/search.md), as batched interfaces. Every call takes
// a whole layer of nodes at once: B below is whatever flat batch the kernel passes.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include "search/state.h"

namespace qwm::search {

// Policy proposals: exactly n candidate actions per state.
class ActionSampler {
 public:
  virtual ~ActionSampler() = default;
  // states [B, ...] -> actions [B, n, A].
  virtual torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) = 0;
};

// The learned world model.
class WorldModel {
 public:
  virtual ~WorldModel() = default;
  // states [B, ...], actions [B, A] -> k next states per row: every member [B, k, ...].
  virtual State step(const State& states, const torch::Tensor& actions, int64_t k,
                     at::Generator& generator) = 0;
  // True when the k samples are always identical copies (then the kernel may call k = 1 and
  // broadcast, see SearchParams::collapse_deterministic).
  virtual bool is_deterministic() const = 0;
};

// Q(s, a) reduced the way the search uses it (for an ensemble: the mean unless configured).
class Critic {
 public:
  virtual ~Critic() = default;
  // states [B, ...], actions [B, A] -> [B].
  virtual torch::Tensor q(const State& states, const torch::Tensor& actions) = 0;

  // Q and its uncertainty (an ensemble: the std over members), both [B], in one evaluation. A
  // critic without an uncertainty estimate leaves `spread` undefined (the default).
  struct Estimate {
    torch::Tensor q, spread;
  };
  virtual Estimate q_with_spread(const State& states, const torch::Tensor& actions) {
    return {q(states, actions), torch::Tensor()};
  }

  // False for a state value V(s), which ignores its actions: a kernel may then skip drawing them
  // and pass an undefined tensor (the Gumbel search does at every node it evaluates).
  virtual bool reads_actions() const { return true; }
};

// Optional reward model; absent means r = 0 everywhere (the sparse setting).
class RewardModel {
 public:
  virtual ~RewardModel() = default;
  // states [B, ...], actions [B, A] -> [B].
  virtual torch::Tensor reward(const State& states, const torch::Tensor& actions) = 0;

  // The same, given `next`, the search's world model's next state of each row (one sample, every
  // member [B, ...]). A reward read off the predicted state (EZ-V2's r(z')) overrides this to
  // read it there instead of stepping its model again.
  virtual torch::Tensor reward_given_next(const State& states, const torch::Tensor& actions, const State& /*next*/) {
    return reward(states, actions);
  }
};

}  // namespace qwm::search
