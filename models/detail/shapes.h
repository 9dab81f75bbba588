#pragma once
// Shape checks that throw std::invalid_argument with the offending shape (not a torch backtrace).
#include <torch/types.h>

#include <stdexcept>
#include <string>

namespace qwm::models::detail {

inline std::string shape_string(const torch::Tensor& t) {
  if (!t.defined()) return "<undefined>";
  std::string text = "[";
  for (int64_t d = 0; d < t.dim(); ++d) text += (d ? ", " : "") + std::to_string(t.size(d));
  return text + "]";
}

inline void require(bool condition, const std::string& message) {
  if (!condition) throw std::invalid_argument(message);
}

// t must be defined, have rank `rank` (or one of rank_a/rank_b) and last dimension `last`.
inline void require_last_dim(const torch::Tensor& t, int64_t last, const std::string& what) {
  require(t.defined() && t.dim() >= 1 && t.size(-1) == last,
          what + ": expected last dimension " + std::to_string(last) + ", got " + shape_string(t));
}

}  // namespace qwm::models::detail
