// World-model pretraining on a toy whose dynamics are known: s' = s + 0.2 a (reach1d's, away from
// the walls). The trained model must beat the "nothing moves" guess on held-out demos at every
// horizon, and open-loop error must be computed over windows that stay inside one demo.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/checkpoint.h"
#include "qwm/qwm_policy.h"
#include "qwm/reach_demos.h"
#include "qwm/world_model_training.h"

namespace qwm {
namespace {

TEST(WorldModel, PretrainingBeatsTheCopyBaselineOnHeldOutDemos) {
  const auto demos = reach_expert_demos(30, 7);
  WorldModelTrainingOptions options;
  options.model.hidden_sizes = {64, 64};
  options.steps = 600;
  options.batch = 128;
  options.lr = 3e-3;
  options.eval_every = 300;
  options.validation_fraction = 0.2;
  int reports = 0;
  WorldModelReport report;
  auto model = train_world_model(demos, options, report, [&](int64_t, double, const std::vector<HorizonError>&) { ++reports; });
  EXPECT_EQ(reports, 2);
  EXPECT_EQ(report.validation_demos, 6);
  EXPECT_EQ(report.train_transitions + report.validation_transitions, demos.transitions.size());
  ASSERT_EQ(report.errors.size(), 3u);
  for (const auto& e : report.errors) {
    EXPECT_GT(e.validation_windows, 0);
    EXPECT_LT(e.validation_mse, 0.25 * e.validation_copy_mse) << "horizon " << e.horizon;
  }
  // Windows never cross demo boundaries: h-step windows = sum over demos of (length - h + 1).
  int64_t expected = 0;
  for (auto length : demos.episode_lengths) expected += std::max<int64_t>(0, length - 4 + 1);
  std::vector<int64_t> all(demos.episode_starts.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int64_t>(i);
  EXPECT_EQ(open_loop_errors(model, demos, all, {4})[0].train_windows, expected);

  // Saved and reloaded frozen, with the same predictions; wrong dims are refused.
  const std::string path = ::testing::TempDir() + "qwm_wm_test.pt";
  models::save_model(model, path);
  auto frozen = load_frozen_world_model(path, 2, 1, torch::kCPU);
  const auto s = torch::tensor({{0.f, 0.5f}}), a = torch::tensor({{1.f}});
  EXPECT_TRUE(torch::allclose(frozen->predict(s, a), model->predict(s, a)));
  EXPECT_NEAR(frozen->predict(s, a)[0][0].item<float>(), 0.2f, 0.05f);
  EXPECT_THROW(load_frozen_world_model(path, 3, 1, torch::kCPU), std::runtime_error);
}

}  // namespace
}  // namespace qwm
