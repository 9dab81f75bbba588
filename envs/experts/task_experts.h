#pragma once
// Factories of the per-task experts (one .cpp each); make_expert() in expert.cpp dispatches here.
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
// The pixel tasks (libero_2, libero_28, libero_29, libero_60, libero_79), libero_experts.cpp.
std::unique_ptr<Expert> make_libero_expert(const std::string& task, const Skill& skill, uint64_t seed);

}  // namespace qwm::envs::experts
