#include "search/sequential_halving.h"

#include <c10/core/InferenceMode.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include <cmath>
#include <limits>
#include <stdexcept>

#include "models/random.h"

namespace qwm::search {

void SequentialHalvingParams::validate() const {
  if (simulations < 1) throw std::invalid_argument(fmt::format("sequential halving: simulations = {}: must be >= 1", simulations));
  if (!std::isfinite(c_visit) || c_visit < 0)
    throw std::invalid_argument(fmt::format("sequential halving: c_visit = {}: must be finite and >= 0", c_visit));
  if (!std::isfinite(c_scale) || c_scale < 0)
    throw std::invalid_argument(fmt::format("sequential halving: c_scale = {}: must be finite and >= 0", c_scale));
}

torch::Tensor gumbel_noise(at::IntArrayRef shape, const torch::TensorOptions& options, at::Generator& generator) {
  const double tiny = std::numeric_limits<float>::min();
  const auto u = models::standard_uniform(shape, options, generator).clamp(tiny, 1.0 - 1e-7);
  return -torch::log(-torch::log(u));
}

HalvingResult sequential_halving(const torch::Tensor& logits, const torch::Tensor& gumbel, const Simulate& simulate,
                                 const SequentialHalvingParams& params) {
  params.validate();
  if (logits.dim() != 2 || !gumbel.sizes().equals(logits.sizes()))
    throw std::invalid_argument(fmt::format("sequential halving: logits [{}] and gumbel [{}] must be the same [B, m]",
                                            fmt::join(logits.sizes(), ", "), fmt::join(gumbel.sizes(), ", ")));
  const int64_t batch = logits.size(0), arms = logits.size(1);
  const auto long_options = logits.options().dtype(torch::kLong);
  HalvingResult result;
  result.visits = torch::zeros({batch, arms}, long_options);
  auto value_sum = torch::zeros({batch, arms}, logits.options());
  const auto prior = gumbel + logits;
  const double neg_inf = -std::numeric_limits<double>::infinity();
  auto scores = [&] {
    result.q = torch::where(result.visits > 0, value_sum / result.visits.clamp_min(1), torch::zeros_like(value_sum));
    const auto max_visits = result.visits.amax(1, true).to(logits.scalar_type());
    return prior + (params.c_visit + max_visits) * params.c_scale * result.q;
  };
  // The arms still in, best first; every root keeps the same number.
  auto remaining = torch::arange(arms, long_options).unsqueeze(0).expand({batch, arms}).contiguous();
  const int64_t phases = arms > 1 ? static_cast<int64_t>(std::ceil(std::log2(static_cast<double>(arms)))) : 1;
  int64_t used = 0;  // simulations per root so far
  for (int64_t phase = 0; phase < phases; ++phase) {
    const int64_t alive = remaining.size(1);
    // An even share of the budget per phase; the last phase gets what is left. Every arm still
    // in gets at least one simulation, which may overrun a budget below m + m/2 + ... .
    const int64_t share = phase + 1 < phases ? params.simulations / (phases * alive) : (params.simulations - used) / alive;
    const int64_t per_arm = std::max<int64_t>(1, share);
    used += per_arm * alive;
    for (int64_t visit = 0; visit < per_arm; ++visit) {
      const auto values = simulate(remaining);
      if (!values.sizes().equals(remaining.sizes()))
        throw std::runtime_error(fmt::format("sequential halving: simulate returned [{}] for arms [{}]",
                                             fmt::join(values.sizes(), ", "), fmt::join(remaining.sizes(), ", ")));
      value_sum.scatter_add_(1, remaining, values.to(value_sum.scalar_type()));
      result.visits.scatter_add_(1, remaining, torch::ones_like(remaining));
    }
    if (alive == 1) break;
    const auto alive_scores = scores().gather(1, remaining);
    // A stable sort keeps the lower arm on ties; NaN ranks last.
    const auto key = torch::where(torch::isnan(alive_scores), torch::full_like(alive_scores, neg_inf), alive_scores);
    const auto order = std::get<1>(torch::sort(key, /*stable=*/true, /*dim=*/1, /*descending=*/true));
    remaining = remaining.gather(1, order.narrow(1, 0, (alive + 1) / 2));
  }
  const auto final_scores = scores();
  auto in = torch::zeros({batch, arms}, logits.options().dtype(torch::kBool));
  in.scatter_(1, remaining, true);
  result.score = torch::where(in, final_scores, torch::full_like(final_scores, neg_inf));
  result.chosen = remaining.select(1, 0);  // ceil(log2 m) halvings leave one arm per root
  return result;
}

}  // namespace qwm::search
