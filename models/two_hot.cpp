#include "models/two_hot.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <cmath>
#include <stdexcept>

namespace qwm::models {

torch::Tensor symlog(const torch::Tensor& x) { return torch::sign(x) * torch::log1p(x.abs()); }

torch::Tensor symexp(const torch::Tensor& x) { return torch::sign(x) * torch::expm1(x.abs()); }

void TwoHot::validate() const {
  if (bins < 2) throw std::invalid_argument(fmt::format("two-hot: bins = {}: must be >= 2", bins));
  if (!std::isfinite(vmin) || !std::isfinite(vmax) || vmin >= vmax)
    throw std::invalid_argument(fmt::format("two-hot: [vmin, vmax] = [{}, {}]: must be finite with vmin < vmax", vmin, vmax));
}

torch::Tensor TwoHot::encode(const torch::Tensor& x) const {
  const auto position = (symlog(x).clamp(vmin, vmax) - vmin) / bin_size();  // in [0, bins - 1]
  // The lower neighbour, at most bins - 2 so that the upper one exists (the top edge then puts
  // its whole weight on the last bin).
  const auto lower = position.floor().clamp_max(static_cast<double>(bins - 2));
  const auto upper_weight = (position - lower).unsqueeze(-1);
  const auto index = lower.to(torch::kLong).unsqueeze(-1);
  auto out = torch::zeros(x.sizes().vec(), x.options()).unsqueeze(-1).repeat_interleave(bins, -1);
  out.scatter_(-1, index, 1 - upper_weight);
  out.scatter_(-1, index + 1, upper_weight);
  return out;
}

torch::Tensor TwoHot::decode(const torch::Tensor& logits) const {
  const auto centres = torch::linspace(vmin, vmax, bins, logits.options());
  return symexp((torch::softmax(logits, -1) * centres).sum(-1));
}

torch::Tensor TwoHot::cross_entropy(const torch::Tensor& logits, const torch::Tensor& target) const {
  return -(encode(target) * torch::log_softmax(logits, -1)).sum(-1);
}

torch::Tensor simnorm(const torch::Tensor& x, int64_t group) {
  const int64_t width = x.size(-1);
  if (group < 1 || width % group != 0)
    throw std::invalid_argument(fmt::format("simnorm: group = {} must be >= 1 and divide the width {}", group, width));
  auto shape = x.sizes().vec();
  shape.back() = width / group;
  shape.push_back(group);
  return torch::softmax(x.reshape(shape), -1).reshape(x.sizes());
}

}  // namespace qwm::models
