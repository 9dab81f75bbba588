#pragma once
// Validation helpers: each throws std::invalid_argument naming "<Struct>.<field>".
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace qwm::models::detail {

inline void require_positive(int64_t value, const std::string& field) {
  if (value <= 0)
    throw std::invalid_argument(field + " must be > 0, got " + std::to_string(value));
}

inline void require_positive_sizes(const std::vector<int64_t>& sizes, const std::string& field) {
  for (size_t i = 0; i < sizes.size(); ++i)
    if (sizes[i] <= 0)
      throw std::invalid_argument(field + "[" + std::to_string(i) + "] must be > 0, got " +
                                  std::to_string(sizes[i]));
}

inline void require_finite(double value, const std::string& field) {
  if (!std::isfinite(value))
    throw std::invalid_argument(field + " must be finite, got " + std::to_string(value));
}

inline void require_less(double low, double high, const std::string& low_field,
                         const std::string& high_field) {
  require_finite(low, low_field);
  require_finite(high, high_field);
  if (!(low < high))
    throw std::invalid_argument(low_field + " (" + std::to_string(low) + ") must be < " +
                                high_field + " (" + std::to_string(high) + ")");
}

}  // namespace qwm::models::detail
