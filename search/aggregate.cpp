#include "search/aggregate.h"

#include <torch/torch.h>

#include <limits>
#include <stdexcept>

namespace qwm::search {

torch::Tensor aggregate(const torch::Tensor& values, int64_t dim, const Aggregation& aggregation) {
  switch (aggregation.kind) {
    case Aggregation::Kind::Max: return values.amax(dim);  // amax propagates NaN
    case Aggregation::Kind::Mean: return values.mean(dim);
    case Aggregation::Kind::Min: return values.amin(dim);
    case Aggregation::Kind::Softmax: {
      const auto weights = torch::softmax(values * aggregation.beta, dim);
      // A zero weight on a -inf value must contribute 0, not 0 * -inf = NaN.
      const auto terms = torch::where(weights == 0, torch::zeros_like(values), weights * values);
      return terms.sum(dim);
    }
    case Aggregation::Kind::LogSumExp:
      return torch::logsumexp(values * aggregation.beta, dim) / aggregation.beta;
  }
  throw std::logic_error("aggregate: invalid Aggregation kind");
}

torch::Tensor combine_values(const torch::Tensor& v_q, const torch::Tensor& v_r, Combine combine,
                             double alpha) {
  switch (combine) {
    case Combine::Sum: return v_q + v_r;
    case Combine::Mean: return (v_q + v_r) * 0.5;
    case Combine::Weighted: return v_q * alpha + v_r * (1.0 - alpha);
  }
  throw std::logic_error("combine_values: invalid Combine");
}

torch::Tensor select_root(const torch::Tensor& scores, const Selection& selection,
                          at::Generator& generator, torch::Tensor* all_nan) {
  const auto is_nan = torch::isnan(scores);
  const auto none_valid = is_nan.all(1);
  if (all_nan != nullptr) *all_nan = none_valid;
  const double neg_inf = -std::numeric_limits<double>::infinity();
  // NaN ranks below every number, -inf included.
  const auto key = torch::where(is_nan, torch::full_like(scores, neg_inf), scores);
  torch::Tensor chosen;
  if (selection.kind == Selection::Kind::Argmax) {
    // The first maximum: among equal keys the lowest index wins (torch::argmax does not promise
    // which one it returns, a stable descending sort does).
    const auto best = key.amax(1, /*keepdim=*/true);
    const auto is_best = (key == best) & ~is_nan;
    const auto positions = torch::arange(scores.size(1), scores.options().dtype(torch::kLong));
    const auto big = torch::full_like(positions, scores.size(1));
    chosen = torch::where(is_best, positions.unsqueeze(0).expand_as(key), big).amin(1);
  } else {
    const auto best = key.amax(1, /*keepdim=*/true);
    // If the best valid score is -inf, the valid candidates share the probability evenly.
    const auto shifted = torch::where(torch::isinf(best) & (best < 0),
                                      torch::where(is_nan, key, torch::zeros_like(key)),
                                      key - best);
    auto probabilities = torch::softmax(shifted / selection.temperature, 1);
    probabilities = torch::where(none_valid.unsqueeze(1), torch::ones_like(probabilities),
                                 probabilities);
    chosen = torch::multinomial(probabilities, 1, /*replacement=*/false, generator).squeeze(1);
  }
  return torch::where(none_valid, torch::zeros_like(chosen), chosen);
}

torch::Tensor gate_override(const torch::Tensor& index, const torch::Tensor& scores,
                            const torch::Tensor& spread, double margin) {
  const auto pick = index.view({-1, 1});
  const auto gain = scores.gather(1, pick).squeeze(1) - scores.select(1, 0);
  auto threshold = torch::zeros_like(gain);
  if (margin > 0.0) {
    if (!spread.defined()) {
      throw std::invalid_argument(
          "search.margin > 0 needs a critic that reports its spread (an ensemble critic)");
    }
    const auto s = spread.to(scores.scalar_type());
    threshold = margin * (s.gather(1, pick).squeeze(1).square() + s.select(1, 0).square()).sqrt();
  }
  const auto anchor_nan = torch::isnan(scores.select(1, 0));
  const auto override_ok = (gain > threshold) | anchor_nan;
  return torch::where(override_ok, index, torch::zeros_like(index));
}

}  // namespace qwm::search
