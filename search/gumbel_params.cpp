#include "search/gumbel_params.h"

#include <fmt/format.h>

#include <cmath>
#include <stdexcept>
#include <string>

namespace qwm::search {

void GumbelParams::validate() const {
  const auto fail = [](const std::string& what) { throw std::invalid_argument("search.gumbel." + what); };
  if (root_samples < 1) fail(fmt::format("root_samples = {}: must be >= 1", root_samples));
  if (policy_samples < 0 || policy_samples > root_samples)
    fail(fmt::format("policy_samples = {}: must be in [0, root_samples = {}]", policy_samples, root_samples));
  if (!std::isfinite(widen) || widen < 0) fail(fmt::format("widen = {}: must be finite and >= 0", widen));
  if (inner_samples < 1) fail(fmt::format("inner_samples = {}: must be >= 1", inner_samples));
  if (simulations < 1) fail(fmt::format("simulations = {}: must be >= 1", simulations));
  if (!std::isfinite(c_visit) || c_visit < 0) fail(fmt::format("c_visit = {}: must be finite and >= 0", c_visit));
  if (!std::isfinite(c_scale) || c_scale < 0) fail(fmt::format("c_scale = {}: must be finite and >= 0", c_scale));
  if (!std::isfinite(discount) || discount < 0 || discount > 1) fail(fmt::format("discount = {}: must be in [0, 1]", discount));
}

}  // namespace qwm::search
