#include "envs/experts/skill.h"

namespace qwm::envs::experts {

Skill proficient_skill() { return Skill{}; }

Skill sample_mixed_skill(std::mt19937_64& rng) {
  const int level = std::uniform_int_distribution<int>(0, 2)(rng);
  std::uniform_real_distribution<double> jitter(0.85, 1.15);  // operators differ within a level
  Skill skill;
  skill.noise_correlation = 0.8;
  skill.pause_min_steps = 3;
  switch (level) {
    case 0:
      skill.tag = "worse";
      skill.speed = 0.6;
      skill.rotation_speed = 0.6;
      skill.action_noise = 0.2;
      skill.pause_probability = 0.02;
      skill.pause_max_steps = 12;
      skill.missed_grasp_probability = 0.5;
      skill.settle_steps_scale = 2.0;
      break;
    case 1:
      skill.tag = "okay";
      skill.speed = 0.75;
      skill.rotation_speed = 0.75;
      skill.action_noise = 0.12;
      skill.pause_probability = 0.015;
      skill.pause_max_steps = 10;
      skill.missed_grasp_probability = 0.3;
      skill.settle_steps_scale = 1.5;
      break;
    default:
      skill.tag = "better";
      skill.speed = 0.9;
      skill.rotation_speed = 0.9;
      skill.action_noise = 0.06;
      skill.pause_probability = 0.01;
      skill.pause_max_steps = 6;
      skill.missed_grasp_probability = 0.15;
      skill.settle_steps_scale = 1.2;
      break;
  }
  skill.speed *= jitter(rng);
  skill.rotation_speed *= jitter(rng);
  skill.action_noise *= jitter(rng);
  return skill;
}

}  // namespace qwm::envs::experts
