#pragma once
// Demonstrations of the reach1d toy (envs/tasks/reach1d.h) from its scripted expert, for tests and
// the quick start.
#include <cstdint>

#include "qwm/replay.h"

namespace qwm {

// `episodes` expert episodes (episode i resets with seed + i), as flat transitions with their starts.
DemoData reach_expert_demos(int episodes, uint64_t seed, int horizon = 30);

}  // namespace qwm
