#pragma once
// Soak testing of the task suite (`qwm soak`, docs/reliability.md): many episodes of uniformly
// random actions, counting what a long training would meet: simulator instabilities (episodes
// MuJoCo ended as unstable), non-finite observations or rewards that left the env, and MuJoCo
// warnings. Episode e resets with seed + e and draws its actions from its own generator seeded
// with seed + e, so a report does not depend on how many workers shared the episodes.
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "envs/env.h"

namespace qwm::envs {

struct SoakOptions {
  int64_t episodes = 100;
  uint64_t seed = 0;
  int workers = 1;  // threads, each stepping its own env
};

struct SoakReport {
  std::string task;
  int64_t episodes = 0, steps = 0;
  int64_t instabilities = 0;           // episodes that ended as unstable
  int64_t nonfinite_observations = 0;  // steps whose observation or reward held NaN or inf
  int64_t successes = 0;               // random actions do succeed now and then
  int64_t truncations = 0;             // episodes that ran to the horizon
  int64_t mujoco_warnings = 0;         // warnings MuJoCo raised during the soak
  int64_t first_unstable_episode = -1; // to replay it: seed + this index
  double seconds = 0;
};

// Runs the soak; any exception an env throws (a bug, not an instability) propagates.
SoakReport soak(const std::function<std::unique_ptr<Env>()>& make, const SoakOptions& options);

}  // namespace qwm::envs
