#pragma once
// The --dtypes option of the benches (bench update, pixel, search, train): compute.dtype values
// measured in turns in one invocation, each against the first (docs/performance.md).
#include <CLI/CLI.hpp>
#include <c10/core/ScalarType.h>

#include <string>
#include <vector>

namespace qwm::bench {

// "float32" -> kFloat32, "bfloat16" -> kBFloat16. Anything else throws std::invalid_argument in one
// line naming the bench and the choices.
c10::ScalarType parse_compute_dtype(const std::string& bench, const std::string& name);
// Every name parsed, in order; an empty list throws too.
std::vector<c10::ScalarType> parse_compute_dtypes(const std::string& bench, const std::vector<std::string>& names);

// --dtypes a,b,... into `dtypes` (its current value is the default shown by --help).
CLI::Option* add_dtypes_option(CLI::App& cmd, std::vector<std::string>& dtypes, const std::string& description);

}  // namespace qwm::bench
