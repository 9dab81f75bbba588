#include "search/mppi_params.h"

#include <fmt/format.h>

#include <cmath>
#include <stdexcept>
#include <string>

namespace qwm::search {

void MppiParams::validate() const {
  const auto fail = [](const std::string& what) { throw std::invalid_argument("search.mppi." + what); };
  if (horizon < 1) fail(fmt::format("horizon = {}: must be >= 1", horizon));
  if (iterations < 1) fail(fmt::format("iterations = {}: must be >= 1", iterations));
  if (samples < 1) fail(fmt::format("samples = {}: must be >= 1 once resolved", samples));
  if (policy_samples < 0 || policy_samples >= samples)
    fail(fmt::format("policy_samples = {}: must be in [0, samples = {}) so that some sequences are sampled",
                     policy_samples, samples));
  if (elites < 1) fail(fmt::format("elites = {}: must be >= 1", elites));
  if (centre_on_policy && policy_samples < 1) fail("centre_on_policy needs policy_samples >= 1");
  if (!std::isfinite(temperature) || temperature <= 0) fail(fmt::format("temperature = {}: must be > 0", temperature));
  if (!std::isfinite(min_std) || min_std < 0) fail(fmt::format("min_std = {}: must be >= 0", min_std));
  if (!std::isfinite(max_std) || max_std < min_std)
    fail(fmt::format("max_std = {}: must be finite and >= min_std = {}", max_std, min_std));
  if (!std::isfinite(discount) || discount < 0 || discount > 1) fail(fmt::format("discount = {}: must be in [0, 1]", discount));
}

}  // namespace qwm::search
