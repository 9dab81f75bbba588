#include "qwm/learning_curves.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <stdexcept>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "models/atomic_file.h"

namespace fs = std::filesystem;

namespace qwm {

std::vector<MetricRow> read_metrics(const std::string& run_dir) {
  const fs::path path = fs::path(run_dir) / "metrics.csv";
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(fmt::format("run '{}' has no metrics.csv: pass a run folder written by qwm train", run_dir));
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::vector<MetricRow> rows;
  size_t begin = 0;
  int line_number = 0;
  while (begin < text.size()) {
    const size_t end = text.find('\n', begin);
    if (end == std::string::npos) break;  // unterminated last line: the writer was interrupted
    const std::string line = text.substr(begin, end - begin);
    begin = end + 1;
    if (++line_number == 1 || line.empty()) continue;  // header
    const auto a = line.find(','), b = line.rfind(',');
    try {
      if (a == std::string::npos || a == b) throw std::invalid_argument("fields");
      size_t used_step = 0, used_value = 0;
      const std::string step_text = line.substr(0, a), value_text = line.substr(b + 1);
      const int64_t step = std::stoll(step_text, &used_step);
      const double value = std::stod(value_text, &used_value);
      if (used_step != step_text.size() || used_value != value_text.size()) throw std::invalid_argument("trailing");
      rows.push_back({step, line.substr(a + 1, b - a - 1), value});
    } catch (const std::logic_error&) {
      throw std::runtime_error(fmt::format("{} line {} is not 'env_steps,metric,value': '{}'", path.string(),
                                           line_number, line));
    }
  }
  return rows;
}

RunCurve read_run_curve(const std::string& run_dir, const std::string& metric) {
  RunCurve curve;
  curve.run_dir = run_dir;
  curve.label = seed_group(run_dir);
  std::set<std::string> present;
  std::map<int64_t, double> by_step;  // a resumed run may repeat a step: the last row wins
  for (const auto& row : read_metrics(run_dir)) {
    present.insert(row.metric);
    if (row.metric == metric) by_step[row.env_steps] = row.value;
  }
  if (by_step.empty()) {
    std::string names;
    for (const auto& name : present) names += (names.empty() ? "" : ", ") + name;
    throw std::runtime_error(fmt::format("run '{}' has no '{}' rows yet (it has: {}); wait for its first evaluation or pick another --metric",
                                         run_dir, metric, names.empty() ? "nothing" : names));
  }
  for (const auto& [step, value] : by_step) {
    curve.steps.push_back(static_cast<double>(step));
    curve.values.push_back(value);
  }
  return curve;
}

std::string run_folder_name(const std::string& run_dir) {
  auto path = fs::path(run_dir).lexically_normal();
  if (path.filename().empty()) path = path.parent_path();
  return path.filename().string();
}

std::string seed_group(const std::string& run_dir) {
  static const std::regex seed_suffix("-s[0-9]+$");
  return std::regex_replace(run_folder_name(run_dir), seed_suffix, "");
}

double normalized_auc(const std::vector<double>& steps, const std::vector<double>& values) {
  if (steps.empty() || steps.size() != values.size()) throw std::invalid_argument("normalized_auc: steps and values must be non-empty and equally long");
  if (steps.size() == 1) return values[0];
  double area = 0;
  for (size_t i = 1; i < steps.size(); ++i) area += 0.5 * (values[i] + values[i - 1]) * (steps[i] - steps[i - 1]);
  return area / (steps.back() - steps.front());
}

std::vector<GroupCurve> aggregate_curves(const std::vector<RunCurve>& runs) {
  std::vector<GroupCurve> groups;
  std::vector<std::vector<const RunCurve*>> members;
  for (const auto& run : runs) {
    auto it = std::find_if(groups.begin(), groups.end(), [&](const GroupCurve& g) { return g.label == run.label; });
    if (it == groups.end()) {
      groups.push_back({});
      groups.back().label = run.label;
      members.emplace_back();
      it = groups.end() - 1;
    }
    it->run_dirs.push_back(run.run_dir);
    members[it - groups.begin()].push_back(&run);
  }
  for (size_t g = 0; g < groups.size(); ++g) {
    auto& group = groups[g];
    std::set<double> shared(members[g][0]->steps.begin(), members[g][0]->steps.end());
    for (const RunCurve* run : members[g]) {
      std::set<double> mine(run->steps.begin(), run->steps.end()), both;
      std::set_intersection(shared.begin(), shared.end(), mine.begin(), mine.end(), std::inserter(both, both.end()));
      shared = both;
    }
    if (shared.empty())
      throw std::runtime_error(fmt::format("the runs of '{}' share no evaluated env step: give them the same train.eval_every", group.label));
    for (double step : shared) {
      std::vector<double> values;
      for (const RunCurve* run : members[g]) {
        const auto at = std::lower_bound(run->steps.begin(), run->steps.end(), step) - run->steps.begin();
        values.push_back(run->values[at]);
      }
      double mean = 0, var = 0;
      for (double v : values) mean += v / values.size();
      for (double v : values) var += (v - mean) * (v - mean) / values.size();
      group.steps.push_back(step);
      group.mean.push_back(mean);
      group.low.push_back(mean - std::sqrt(var));
      group.high.push_back(mean + std::sqrt(var));
    }
    group.auc = normalized_auc(group.steps, group.mean);
    group.final_mean = group.mean.back();
    group.final_std = group.high.back() - group.mean.back();
  }
  return groups;
}

namespace {

// A round tick spacing (1, 2 or 5 times a power of ten) giving about `target` ticks over `span`.
double nice_step(double span, int target) {
  const double raw = span / std::max(target, 1);
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 5.0})
    if (raw <= m * magnitude) return m * magnitude;
  return 10 * magnitude;
}

std::string step_text(double value) {
  if (std::abs(value) >= 1e6) return fmt::format("{:g}M", value / 1e6);
  if (std::abs(value) >= 1e3) return fmt::format("{:g}k", value / 1e3);
  return fmt::format("{:g}", value);
}

// Tableau-10 colours, BGR.
const cv::Scalar kPalette[] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44},  {40, 39, 214},  {189, 103, 148},
                               {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188}, {207, 190, 23}};

}  // namespace

void write_curves_png(const std::vector<GroupCurve>& groups, const PlotOptions& options, const std::string& path) {
  if (groups.empty()) throw std::invalid_argument("nothing to plot: no runs given");
  if (options.width < 320 || options.height < 240) throw std::invalid_argument("plot size must be at least 320 x 240");
  const int left = 80, right = options.width - 250, top = 50, bottom = options.height - 60;
  double x_min = options.x_from_zero ? 0.0 : 1e300, x_max = options.x_from_zero ? 0.0 : -1e300, y_min = options.unit_range ? 0.0 : 1e300, y_max = options.unit_range ? 1.0 : -1e300;
  for (const auto& g : groups) {
    x_max = std::max(x_max, g.steps.back());
    if (!options.x_from_zero) x_min = std::min(x_min, g.steps.front());
    if (!options.unit_range) {
      y_min = std::min(y_min, *std::min_element(g.low.begin(), g.low.end()));
      y_max = std::max(y_max, *std::max_element(g.high.begin(), g.high.end()));
    }
  }
  if (!(x_max > x_min)) x_max = x_min + (x_min == 0 ? 1.0 : std::abs(x_min));
  if (!(y_max > y_min)) { y_min -= 0.5; y_max += 0.5; }
  auto px = [&](double x) {
    return left + static_cast<int>(std::lround(((x - x_min) / (x_max - x_min)) * (right - left)));
  };
  auto py = [&](double y) {
    y = std::clamp(y, y_min, y_max);
    return bottom - static_cast<int>(std::lround((y - y_min) / (y_max - y_min) * (bottom - top)));
  };

  cv::Mat image(options.height, options.width, CV_8UC3, cv::Scalar(255, 255, 255));
  const auto font = cv::FONT_HERSHEY_SIMPLEX;
  const cv::Scalar black(0, 0, 0), grid(225, 225, 225);
  const double x_tick = nice_step(x_max - x_min, 6), y_tick = nice_step(y_max - y_min, 5);
  for (double x = std::ceil(x_min / x_tick) * x_tick; x <= x_max + 1e-9 * (x_max - x_min); x += x_tick) {
    cv::line(image, {px(x), top}, {px(x), bottom}, grid, 1);
    const std::string label = step_text(std::abs(x) < 1e-12 * x_tick ? 0.0 : x);
    const auto size = cv::getTextSize(label, font, 0.45, 1, nullptr);
    cv::putText(image, label, {px(x) - size.width / 2, bottom + 20}, font, 0.45, black, 1, cv::LINE_AA);
  }
  for (double y = std::ceil(y_min / y_tick) * y_tick; y <= y_max + 1e-9 * (y_max - y_min); y += y_tick) {
    cv::line(image, {left, py(y)}, {right, py(y)}, grid, 1);
    const std::string label = fmt::format("{:g}", std::abs(y) < 1e-12 ? 0.0 : y);
    const auto size = cv::getTextSize(label, font, 0.45, 1, nullptr);
    cv::putText(image, label, {left - 8 - size.width, py(y) + 5}, font, 0.45, black, 1, cv::LINE_AA);
  }
  cv::rectangle(image, {left, top}, {right, bottom}, black, 1);

  for (size_t g = 0; g < groups.size(); ++g) {
    const auto& group = groups[g];
    const cv::Scalar colour = kPalette[g % std::size(kPalette)];
    std::vector<cv::Point> band, line;
    for (size_t i = 0; i < group.steps.size(); ++i) band.push_back({px(group.steps[i]), py(group.high[i])});
    for (size_t i = group.steps.size(); i-- > 0;) band.push_back({px(group.steps[i]), py(group.low[i])});
    for (size_t i = 0; i < group.steps.size(); ++i) line.push_back({px(group.steps[i]), py(group.mean[i])});
    cv::Mat overlay = image.clone();
    cv::fillPoly(overlay, std::vector<std::vector<cv::Point>>{band}, colour, cv::LINE_AA);
    cv::addWeighted(overlay, 0.25, image, 0.75, 0, image);
    cv::polylines(image, line, false, colour, 2, cv::LINE_AA);
    for (const auto& p : line) cv::circle(image, p, 3, colour, cv::FILLED, cv::LINE_AA);
    const int legend_y = top + 10 + 44 * static_cast<int>(g);
    cv::line(image, {right + 15, legend_y}, {right + 40, legend_y}, colour, 3, cv::LINE_AA);
    cv::putText(image, group.label, {right + 48, legend_y + 5}, font, 0.45, black, 1, cv::LINE_AA);
    if (options.legend_stats)
      cv::putText(image, fmt::format("n={}  final {:.2f}  AUC {:.2f}", group.run_dirs.size(), group.final_mean, group.auc),
                  {right + 48, legend_y + 23}, font, 0.4, cv::Scalar(80, 80, 80), 1, cv::LINE_AA);
  }
  const std::string& x_label = options.x_label;
  const auto x_size = cv::getTextSize(x_label, font, 0.5, 1, nullptr);
  cv::putText(image, x_label, {(left + right - x_size.width) / 2, options.height - 18}, font, 0.5, black, 1, cv::LINE_AA);
  // The y label is drawn horizontally on its own strip and rotated into place.
  const auto y_size = cv::getTextSize(options.y_label, font, 0.5, 1, nullptr);
  cv::Mat strip(y_size.height + 10, y_size.width + 4, CV_8UC3, cv::Scalar(255, 255, 255));
  cv::putText(strip, options.y_label, {2, y_size.height + 2}, font, 0.5, black, 1, cv::LINE_AA);
  cv::rotate(strip, strip, cv::ROTATE_90_COUNTERCLOCKWISE);
  const int strip_top = std::max(0, (top + bottom - strip.rows) / 2);
  if (strip.rows <= options.height - strip_top) strip.copyTo(image(cv::Rect(8, strip_top, strip.cols, strip.rows)));
  if (!options.title.empty()) cv::putText(image, options.title, {left, top - 18}, font, 0.6, black, 1, cv::LINE_AA);

  std::vector<uchar> png;
  if (!cv::imencode(".png", image, png)) throw std::runtime_error("could not encode the plot as PNG");
  write_file_atomically(path, std::string(png.begin(), png.end()));
}

}  // namespace qwm
