// Learning curves (`qwm plot`): metrics.csv parsing, seed groups, mean / std over seeds at shared
// steps, the normalised area under the curve, and the PNG itself.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "qwm/learning_curves.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

fs::path write_run(const std::string& name, const std::string& csv) {
  const fs::path dir = fs::temp_directory_path() / "qwm_curves" / name;
  fs::create_directories(dir);
  std::ofstream(dir / "metrics.csv") << csv;
  return dir;
}

TEST(LearningCurves, ReadsMetricsSkipsAnInterruptedLastLineAndNamesABadLine) {
  const auto dir = write_run("read", "env_steps,metric,value\n10,eval_success_rate,0.5\n10,q_mean,3\n20,eval_success_rate,0.7\n20,q_me");
  const auto rows = read_metrics(dir.string());
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[2].env_steps, 20);
  EXPECT_EQ(rows[2].metric, "eval_success_rate");
  EXPECT_DOUBLE_EQ(rows[2].value, 0.7);
  const auto bad = write_run("bad", "env_steps,metric,value\n10,eval_success_rate,0.5\nten,eval_success_rate,x\n");
  try {
    read_metrics(bad.string());
    FAIL() << "a malformed line was accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("line 3"), std::string::npos) << e.what();
  }
  EXPECT_THROW(read_metrics((fs::temp_directory_path() / "qwm_curves" / "missing").string()), std::runtime_error);
  EXPECT_THROW(read_run_curve(dir.string(), "no_such_metric"), std::runtime_error);
}

TEST(LearningCurves, SeedSuffixFormsTheGroup) {
  EXPECT_EQ(seed_group("runs/qwm-rlpd-lift-s2"), "qwm-rlpd-lift");
  EXPECT_EQ(seed_group("runs/qwm-rlpd-lift-s12/"), "qwm-rlpd-lift");
  EXPECT_EQ(seed_group("runs/rlpd-lift"), "rlpd-lift");
  EXPECT_EQ(seed_group("runs/lift-s2x"), "lift-s2x");
  EXPECT_EQ(run_folder_name("runs/qwm-rlpd-lift-s12/"), "qwm-rlpd-lift-s12");
}

TEST(LearningCurves, AreaUnderTheCurveIsTheAverageOverTheStepRange) {
  // Trapezoids: 0 -> 1 over [0, 10] is 5, then 1 over [10, 20] is 10: 15 / 20.
  EXPECT_DOUBLE_EQ(normalized_auc({0, 10, 20}, {0, 1, 1}), 0.75);
  EXPECT_DOUBLE_EQ(normalized_auc({5}, {0.4}), 0.4);
  EXPECT_THROW(normalized_auc({}, {}), std::invalid_argument);
}

TEST(LearningCurves, SeedsAverageAtTheStepsAllOfThemReached) {
  std::vector<RunCurve> runs = {{"a-s0", "a", {10, 20, 30}, {0.0, 0.5, 1.0}},
                                {"a-s1", "a", {10, 20}, {0.2, 0.9}},
                                {"b-s0", "b", {10}, {0.3}}};
  const auto groups = aggregate_curves(runs);
  ASSERT_EQ(groups.size(), 2u);
  const auto& a = groups[0];
  EXPECT_EQ(a.label, "a");
  EXPECT_EQ(a.run_dirs.size(), 2u);
  ASSERT_EQ(a.steps, (std::vector<double>{10, 20}));  // step 30 is not shared
  EXPECT_NEAR(a.mean[0], 0.1, 1e-12);
  EXPECT_NEAR(a.mean[1], 0.7, 1e-12);
  EXPECT_NEAR(a.high[1] - a.mean[1], 0.2, 1e-12);  // population std of {0.5, 0.9}
  EXPECT_NEAR(a.low[0], 0.0, 1e-12);
  EXPECT_NEAR(a.auc, 0.4, 1e-12);
  EXPECT_NEAR(a.final_mean, 0.7, 1e-12);
  EXPECT_EQ(groups[1].label, "b");
  EXPECT_THROW(aggregate_curves({{"c-s0", "c", {10}, {0}}, {"c-s1", "c", {20}, {0}}}), std::runtime_error);
}

TEST(LearningCurves, PngHasTheRequestedSizeAndDrawsEachCurve) {
  GroupCurve flat;
  flat.label = "flat";
  flat.run_dirs = {"x"};
  flat.steps = {0, 5000, 10000};
  flat.mean = flat.low = flat.high = {0.5, 0.5, 0.5};
  PlotOptions options;
  options.width = 640;
  options.height = 400;
  const auto path = (fs::temp_directory_path() / "qwm_curves" / "plot.png").string();
  fs::remove(path);
  write_curves_png({flat}, options, path);
  const cv::Mat image = cv::imread(path);
  ASSERT_FALSE(image.empty());
  EXPECT_EQ(image.cols, 640);
  EXPECT_EQ(image.rows, 400);
  // The curve is the first palette colour (BGR 180, 119, 31) on the row of y = 0.5, halfway across.
  const int top = 50, bottom = 400 - 60, left = 80, right = 640 - 250;
  const auto pixel = image.at<cv::Vec3b>((top + bottom) / 2, (left + right) / 2);
  EXPECT_NEAR(pixel[0], 180, 30);
  EXPECT_NEAR(pixel[2], 31, 30);
  EXPECT_THROW(write_curves_png({flat}, options, "/nonexistent-folder/plot.png"), std::runtime_error);
  EXPECT_THROW(write_curves_png({}, options, path), std::invalid_argument);
}

}  // namespace
}  // namespace qwm
