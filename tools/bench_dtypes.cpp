#ifdef QWM_BUILD_BENCH
#include "tools/bench_dtypes.h"

#include <fmt/format.h>

#include <stdexcept>

namespace qwm::bench {

c10::ScalarType parse_compute_dtype(const std::string& bench, const std::string& name) {
  if (name == "float32") return c10::ScalarType::Float;
  if (name == "bfloat16") return c10::ScalarType::BFloat16;
  throw std::invalid_argument(fmt::format("bench {}: --dtypes has '{}': use float32 or bfloat16", bench, name));
}

std::vector<c10::ScalarType> parse_compute_dtypes(const std::string& bench, const std::vector<std::string>& names) {
  if (names.empty()) throw std::invalid_argument(fmt::format("bench {}: --dtypes is empty: use float32 or bfloat16", bench));
  std::vector<c10::ScalarType> dtypes;
  for (const auto& name : names) dtypes.push_back(parse_compute_dtype(bench, name));
  return dtypes;
}

CLI::Option* add_dtypes_option(CLI::App& cmd, std::vector<std::string>& dtypes, const std::string& description) {
  return cmd.add_option("--dtypes", dtypes, description + " (compute.dtype: float32, bfloat16)")
      ->delimiter(',')
      ->capture_default_str();
}

}  // namespace qwm::bench
#endif  // QWM_BUILD_BENCH
