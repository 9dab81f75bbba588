#pragma once
// How well a scripted demonstrator moves: the knobs that separate "ph" (clean) from "mh"
// (mixed-skill operators, tagged worse / okay / better as in Robomimic's MH datasets).
#include <cstdint>
#include <random>
#include <string>

namespace qwm::envs::experts {

struct Skill {
  std::string tag = "ph";
  double speed = 1.0;               // cap on |translation action| per axis (1 = 0.05 m per step)
  double rotation_speed = 1.0;      // cap on |rotation action| per axis (1 = 0.5 rad per step)
  double action_noise = 0.0;        // std of the (temporally correlated) noise on the 6 arm dims
  double noise_correlation = 0.0;   // AR(1) coefficient of that noise per step
  double pause_probability = 0.0;   // per-step chance of a hesitation in free-space phases
  int pause_min_steps = 0, pause_max_steps = 0;
  double missed_grasp_probability = 0.0;  // chance the first grasp closes too high, then retries
  double settle_steps_scale = 1.0;  // longer waits at grasp/release
};

// Proficient: full speed, no noise, no hesitations, no deliberate misses.
Skill proficient_skill();
// Multi-human: draws a level (a third each) and the level's parameters from `rng`.
Skill sample_mixed_skill(std::mt19937_64& rng);

}  // namespace qwm::envs::experts
