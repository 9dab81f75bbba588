#include "models/running_scale.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace qwm::models {

double percentile(const torch::Tensor& x, double q) {
  if (x.numel() == 0) throw std::invalid_argument("percentile of an empty tensor");
  if (!(q >= 0 && q <= 100)) throw std::invalid_argument(fmt::format("percentile q = {}: must be in [0, 100]", q));
  const auto sorted = std::get<0>(torch::sort(x.detach().flatten().to(torch::kDouble)));
  const double position = q * static_cast<double>(sorted.numel() - 1) / 100.0;
  const auto lower = static_cast<int64_t>(std::floor(position));
  const auto upper = std::min<int64_t>(lower + 1, sorted.numel() - 1);
  const double weight = position - static_cast<double>(lower);
  return (1 - weight) * sorted[lower].item<double>() + weight * sorted[upper].item<double>();
}

RunningScale::RunningScale(double tau) : tau_(tau) {
  if (!(tau > 0 && tau <= 1)) throw std::invalid_argument(fmt::format("RunningScale: tau = {}: must be in (0, 1]", tau));
}

void RunningScale::update(const torch::Tensor& x) {
  const double range = std::max(1.0, percentile(x, 95) - percentile(x, 5));
  if (std::isfinite(range)) value_ += tau_ * (range - value_);
}

void RunningScale::set_value(double value) {
  if (!std::isfinite(value) || value < 1)
    throw std::invalid_argument(fmt::format("RunningScale: value = {}: must be finite and >= 1", value));
  value_ = value;
}

}  // namespace qwm::models
