// bfloat16 mixed precision of the state world model (compute.dtype; docs/performance.md,
// "bfloat16 world model in the search"): what it may change and what it must not.
//
// - Without an autograd graph (the search) its predictions stay within 1 % of float32's, measured
//   on the predicted change s' - s, for the deterministic model and a Gaussian ensemble.
// - It is really bf16 there, and float32 mode is the float32 path unchanged.
// - With grad mode on (train-wm's loss) it is float32, bit for bit.
// - The bf16 weight copies follow every change of the weights.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <string>

#include "models/dynamics_model.h"

namespace qwm::models {
namespace {

constexpr int64_t kState = 19, kAction = 7;

DynamicsModelOptions deterministic_options() {
  DynamicsModelOptions o;
  o.state_dim = kState;
  o.action_dim = kAction;
  o.hidden_sizes = {64, 64, 64};
  return o;
}

DynamicsModelOptions gaussian_ensemble_options() {
  DynamicsModelOptions o = deterministic_options();
  o.ensemble_size = 3;
  o.gaussian = true;
  o.layer_norm = true;
  return o;
}

struct Transitions {
  torch::Tensor s, a, s_next;
};

// States away from zero with small changes, as a task's are; the model normalises by their statistics.
Transitions transitions(int64_t rows = 256) {
  const torch::Tensor s = 2.0 * torch::randn({rows, kState}) + 1.0;
  return {s, torch::rand({rows, kAction}) * 2 - 1, s + 0.05 * torch::randn({rows, kState})};
}

DynamicsModel model_with(const DynamicsModelOptions& options, const Transitions& data) {
  DynamicsModel model(options);
  model->set_normalization_from_transitions(data.s, data.a, data.s_next);
  return model;
}

double relative_error(const torch::Tensor& actual, const torch::Tensor& expected) {
  return ((actual - expected).norm() / expected.norm()).item<double>();
}

// predict and sample (the same generator seed) in one dtype, as the search calls them.
struct Predictions {
  torch::Tensor mean, samples;
};

Predictions predictions(DynamicsModel& model, c10::ScalarType dtype, const Transitions& data) {
  model->set_compute_dtype(dtype);
  c10::InferenceMode guard;
  at::Generator generator = at::detail::createCPUGenerator(5);
  return {model->predict(data.s, data.a), model->sample(data.s, data.a, 4, generator)};
}

TEST(Bfloat16WorldModel, PredictionsAreWithinOnePercentOfFloat32) {
  for (const auto& options : {deterministic_options(), gaussian_ensemble_options()}) {
    torch::manual_seed(3);
    const Transitions data = transitions();
    DynamicsModel model = model_with(options, data);
    const Predictions f32 = predictions(model, torch::kFloat32, data);
    const Predictions b16 = predictions(model, torch::kBFloat16, data);
    EXPECT_EQ(b16.mean.scalar_type(), torch::kFloat32);
    EXPECT_EQ(b16.samples.scalar_type(), torch::kFloat32);
    const torch::Tensor s = data.s, s_k = data.s.unsqueeze(1);
    const double mean_error = relative_error(b16.mean - s, f32.mean - s);
    const double sample_error = relative_error(b16.samples - s_k, f32.samples - s_k);
    const std::string members = std::to_string(options.ensemble_size);  // --gtest_output=xml shows them
    RecordProperty("predict_error_members_" + members, std::to_string(mean_error));
    RecordProperty("sample_error_members_" + members, std::to_string(sample_error));
    EXPECT_LT(mean_error, 0.01) << "members " << options.ensemble_size;
    EXPECT_LT(sample_error, 0.01) << "members " << options.ensemble_size;
    EXPECT_GT(mean_error, 0.0) << "bf16 mode must really multiply in bf16";
  }
}

TEST(Bfloat16WorldModel, Float32ModeIsTheFloat32PathUnchanged) {
  torch::manual_seed(4);
  const Transitions data = transitions();
  DynamicsModel model = model_with(gaussian_ensemble_options(), data);
  DynamicsModel twin = std::dynamic_pointer_cast<DynamicsModelImpl>(model->clone());
  EXPECT_EQ(model->compute_dtype(), torch::kFloat32);
  predictions(model, torch::kBFloat16, data);  // a bf16 round trip leaves nothing behind
  const Predictions back = predictions(model, torch::kFloat32, data);
  c10::InferenceMode guard;
  at::Generator generator = at::detail::createCPUGenerator(5);
  EXPECT_TRUE(torch::equal(back.mean, twin->predict(data.s, data.a)));
  EXPECT_TRUE(torch::equal(back.samples, twin->sample(data.s, data.a, 4, generator)));
}

TEST(Bfloat16WorldModel, TrainingLossUnderAutogradIsFloat32BitForBit) {
  torch::manual_seed(5);
  const Transitions data = transitions();
  for (const auto& options : {deterministic_options(), gaussian_ensemble_options()}) {
    DynamicsModel model = model_with(options, data);
    DynamicsModel twin = std::dynamic_pointer_cast<DynamicsModelImpl>(model->clone());
    model->set_compute_dtype(torch::kBFloat16);
    const torch::Tensor loss = model->loss(data.s, data.a, data.s_next);
    EXPECT_TRUE(torch::equal(loss, twin->loss(data.s, data.a, data.s_next)));
    loss.backward();
    for (const auto& p : model->parameters()) EXPECT_EQ(p.grad().scalar_type(), torch::kFloat32);
  }
}

TEST(Bfloat16WorldModel, ItsBf16WeightCopiesFollowAChangeOfTheWeights) {
  torch::manual_seed(6);
  const Transitions data = transitions();
  DynamicsModel model = model_with(deterministic_options(), data);
  DynamicsModel other = model_with(deterministic_options(), data);  // other random weights
  const Predictions before = predictions(model, torch::kBFloat16, data);  // makes the copies
  {
    torch::NoGradGuard no_grad;
    const auto from = other->parameters();
    auto to = model->parameters();
    for (size_t i = 0; i < to.size(); ++i) to[i].copy_(from[i]);
  }
  const Predictions after = predictions(model, torch::kBFloat16, data);
  EXPECT_FALSE(torch::equal(after.mean, before.mean));
  EXPECT_TRUE(torch::equal(after.mean, predictions(other, torch::kBFloat16, data).mean));
}

}  // namespace
}  // namespace qwm::models
