#pragma once
// The language instructions of the five pixel tasks and their token ids (docs/envs.md).
// The vocabulary is fixed: the sorted distinct words of the five instructions, ids 1..V, with 0
// kept for padding; every instruction is padded to kInstructionTokens ids.
#include <cstdint>
#include <string>
#include <vector>

namespace qwm::envs::tasks {

inline constexpr int kInstructionTokens = 16;

const std::vector<std::string>& instruction_vocabulary();  // sorted, id = index + 1
// Throws std::invalid_argument naming a word outside the vocabulary, or if too long.
std::vector<int64_t> tokenize_instruction(const std::string& instruction);

}  // namespace qwm::envs::tasks
