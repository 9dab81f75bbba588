#pragma once
// Factories of the per-task experts (one .cpp each); the task registry (envs/registry.cpp) names
// each task's, and make_expert() in expert.cpp calls it.
#include <cstdint>
#include <memory>
#include <string>

#include "envs/experts/expert.h"
#include "envs/experts/skill.h"

namespace qwm::envs::experts {

std::unique_ptr<Expert> make_lift_expert(const Skill& skill, uint64_t seed);
std::unique_ptr<Expert> make_can_expert(const Skill& skill, uint64_t seed);
std::unique_ptr<Expert> make_square_expert(const Skill& skill, uint64_t seed);
std::unique_ptr<Expert> make_tool_hang_expert(const Skill& skill, uint64_t seed);
// The pixel tasks' (libero_experts.cpp): a bowl into the open top drawer (libero_2, libero_29), the
// drawer pushed shut (libero_28), the left bowl into the tray (libero_60), the book into the caddy
// (libero_79).
std::unique_ptr<Expert> make_bowl_in_drawer_expert(const Skill& skill, uint64_t seed);
std::unique_ptr<Expert> make_close_drawer_expert(const Skill& skill, uint64_t seed);
std::unique_ptr<Expert> make_bowl_in_tray_expert(const Skill& skill, uint64_t seed);
std::unique_ptr<Expert> make_book_in_caddy_expert(const Skill& skill, uint64_t seed);

}  // namespace qwm::envs::experts
