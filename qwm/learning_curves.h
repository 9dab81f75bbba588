#pragma once
// Learning curves of training runs: reading metrics.csv, grouping the seeds of one configuration,
// mean and spread over seeds, area under the curve, and drawing them as a PNG (`qwm plot`).
#include <cstdint>
#include <string>
#include <vector>

namespace qwm {

// One row of a run's metrics.csv (long format: env_steps,metric,value).
struct MetricRow {
  int64_t env_steps;
  std::string metric;
  double value;
};
// Every row of <run_dir>/metrics.csv. A malformed line throws, naming the file and line; an
// unterminated last line (a run killed mid-write) is skipped.
std::vector<MetricRow> read_metrics(const std::string& run_dir);

struct RunCurve {
  std::string run_dir, label;  // label: the group this run belongs to
  std::vector<double> steps, values;
};
// The `metric` rows of one run, by env step. Throws if the run has no such rows (listing the
// metrics it has).
RunCurve read_run_curve(const std::string& run_dir, const std::string& metric);

// The name of a run folder: "runs/a" and "runs/a/" are both run "a".
std::string run_folder_name(const std::string& run_dir);
// The group of a run folder: its name without a trailing seed suffix "-s<digits>", so
// runs/qwm-rlpd-lift-s0 .. -s2 form one curve.
std::string seed_group(const std::string& run_dir);

struct GroupCurve {
  std::string label;
  std::vector<std::string> run_dirs;
  std::vector<double> steps;  // the env steps every run of the group has evaluated
  std::vector<double> mean, low, high;  // mean and mean -+ one standard deviation over runs
  double auc = 0;             // mean of the curve over its step range (trapezoid rule)
  double final_mean = 0, final_std = 0;
};
// Groups runs by label (first-seen order) and aggregates them at the steps all of a group's runs
// share. Throws if a group's runs share no evaluated step.
std::vector<GroupCurve> aggregate_curves(const std::vector<RunCurve>& runs);

// Trapezoid area under (steps, values) divided by the step range: the average value over
// training (a single point gives its value).
double normalized_auc(const std::vector<double>& steps, const std::vector<double>& values);

struct PlotOptions {
  std::string title, y_label = "success rate", x_label = "env steps";
  int width = 960, height = 600;
  bool unit_range = true;   // y axis 0..1 (success rates); false: fit the data
  bool x_from_zero = true;  // x axis from 0 (env steps); false: from the smallest x
  bool legend_stats = true; // the legend shows runs, final value and AUC of each curve
};
// Draws the group curves (mean line, shaded +-1 std band) with axes and a legend, and writes the
// PNG atomically (temp file, then rename). Throws if the file cannot be written.
void write_curves_png(const std::vector<GroupCurve>& groups, const PlotOptions& options, const std::string& path);

}  // namespace qwm
