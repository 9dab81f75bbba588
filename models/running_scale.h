#pragma once
// TD-MPC2's running scale of Q for its policy loss (docs/models.md, "Two-hot regression and
// SimNorm"): an exponential moving average, at rate tau, of the 5-95 percentile range of the
// values it is shown, never below 1; the policy maximises Q / scale so that its step size does not
// depend on the task's reward scale.
#include <torch/types.h>

namespace qwm::models {

class RunningScale {
 public:
  explicit RunningScale(double tau = 0.01);

  // Moves the scale towards max(1, p95(x) - p5(x)), percentiles over all of x, interpolated
  // linearly between the sorted values (as torch.quantile's default).
  void update(const torch::Tensor& x);
  // x / scale.
  torch::Tensor operator()(const torch::Tensor& x) const { return x / value_; }

  double value() const { return value_; }
  void set_value(double value);  // a checkpoint's; std::invalid_argument unless finite and >= 1

 private:
  double tau_;
  double value_ = 1.0;
};

// The q-th percentile (0 <= q <= 100) of all of x, linearly interpolated between sorted values.
double percentile(const torch::Tensor& x, double q);

}  // namespace qwm::models
