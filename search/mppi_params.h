#pragma once
// search.mppi (and tdmpc2.mppi): the settings of MPPI (search/mppi.h), TD-MPC2's defaults.
#include <cstdint>

namespace qwm::search {

struct MppiParams {
  int64_t horizon = 3;          // H: steps of each action sequence
  int64_t iterations = 6;       // refits of the sampling distribution
  int64_t samples = 512;        // sequences per iteration, the policy's included (0: match the tree search, see matched_samples)
  int64_t policy_samples = 24;  // of which rollouts of the policy
  int64_t elites = 64;          // the best sequences the distribution is refit to (at most samples)
  double temperature = 0.5;     // multiplies G - max G in the elite weights (TD-MPC2's convention)
  double min_std = 0.05;        // bounds of the per-step std
  double max_std = 2.0;
  double discount = 0.99;       // of the sequence value G
  bool warm_start = true;       // reuse the previous mean of a continuing episode
  // Not TD-MPC2's: every decision's sampling mean starts at policy sequence 0 (the warm start
  // aside), so that the Gaussian explores around the policy's own plan; needs policy_samples >= 1.
  bool centre_on_policy = false;

  // Throws std::invalid_argument naming the first bad field (samples must be resolved, > 0).
  void validate() const;
};

}  // namespace qwm::search
