#include "envs/tasks/libero_language.h"

#include "envs/pixel_tasks.h"

#include <fmt/format.h>

#include <algorithm>
#include <set>
#include <sstream>
#include <stdexcept>

namespace qwm::envs::tasks {
namespace {

std::vector<std::string> words(const std::string& text) {
  std::istringstream stream(text);
  std::vector<std::string> out;
  for (std::string word; stream >> word;) out.push_back(word);
  return out;
}

}  // namespace

const std::vector<std::string>& instruction_vocabulary() {
  static const std::vector<std::string> vocabulary = [] {
    std::set<std::string> distinct;
    for (const auto& task : pixel_tasks()) {
      for (auto& word : words(task.instruction)) distinct.insert(word);
    }
    return std::vector<std::string>(distinct.begin(), distinct.end());
  }();
  return vocabulary;
}

std::vector<int64_t> tokenize_instruction(const std::string& instruction) {
  const auto& vocabulary = instruction_vocabulary();
  const auto split = words(instruction);
  if (split.size() > static_cast<size_t>(kInstructionTokens)) {
    throw std::invalid_argument(fmt::format("instruction '{}' has {} words; at most {} fit", instruction,
                                            split.size(), kInstructionTokens));
  }
  std::vector<int64_t> ids(kInstructionTokens, 0);
  for (size_t i = 0; i < split.size(); ++i) {
    auto it = std::lower_bound(vocabulary.begin(), vocabulary.end(), split[i]);
    if (it == vocabulary.end() || *it != split[i]) {
      throw std::invalid_argument(fmt::format("instruction word '{}' is not in the pixel tasks' vocabulary",
                                              split[i]));
    }
    ids[i] = 1 + (it - vocabulary.begin());
  }
  return ids;
}

}  // namespace qwm::envs::tasks
