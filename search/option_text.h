#pragma once
// Helpers of the option parsers (search/tree_params.cpp, search/adapter_params.cpp): the text forms
// "name" and "name(number)", read case-insensitively with spaces ignored.
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <string>

namespace qwm::search::option_text {

inline std::string normalised(const std::string& text) {
  std::string out;
  for (char c : text) {
    if (!std::isspace(static_cast<unsigned char>(c))) {
      out += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    }
  }
  return out;
}

// Splits "name(number)" into name and number; returns false when there is no parenthesis.
inline bool split_call(const std::string& text, std::string& name, double& value, bool& number_ok) {
  const auto open = text.find('(');
  if (open == std::string::npos) return false;
  name = text.substr(0, open);
  number_ok = false;
  if (text.back() != ')' || text.size() < open + 3) return true;
  const std::string inner = text.substr(open + 1, text.size() - open - 2);
  char* end = nullptr;
  value = std::strtod(inner.c_str(), &end);
  number_ok = end == inner.c_str() + inner.size() && std::isfinite(value);
  return true;
}

}  // namespace qwm::search::option_text
