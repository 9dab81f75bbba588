// `qwm plot`: success-vs-env-steps curves of several runs (mean and +-1 std band over the seeds of
// each configuration) as a PNG, plus a table of final success and area under the curve.
#include <fmt/format.h>

#include <algorithm>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "qwm/learning_curves.h"
#include "tools/command_registry.h"

namespace fs = std::filesystem;

namespace {

struct PlotCommandOptions {
  std::vector<std::string> runs;
  std::string out, metric = "eval_success_rate";
  bool separate = false;
  qwm::PlotOptions plot;
};

// A folder with a metrics.csv is a run; a folder without one stands for the runs directly inside it.
std::vector<std::string> expand_run_folders(const std::vector<std::string>& paths) {
  std::vector<std::string> runs;
  for (const auto& path : paths) {
    if (!fs::is_directory(path)) throw std::runtime_error(fmt::format("'{}' is not a folder: pass run folders (runs/<name>) or a folder of them", path));
    if (fs::exists(fs::path(path) / "metrics.csv")) {
      runs.push_back(path);
      continue;
    }
    std::vector<std::string> inside;
    for (const auto& entry : fs::directory_iterator(path))
      if (entry.is_directory() && fs::exists(entry.path() / "metrics.csv")) inside.push_back(entry.path().string());
    if (inside.empty()) throw std::runtime_error(fmt::format("'{}' has no metrics.csv and no run folders inside: pass folders written by qwm train", path));
    std::sort(inside.begin(), inside.end());
    runs.insert(runs.end(), inside.begin(), inside.end());
  }
  return runs;
}

qwm::cli::Command plot_command("plot", "learning curves of runs as a PNG: qwm plot DIR... --out F.png",
    [](CLI::App& cmd) {
      auto o = std::make_shared<PlotCommandOptions>();
      cmd.add_option("runs", o->runs, "run folders, or folders of run folders; runs named <name>-s<seed> are averaged")->required();
      cmd.add_option("--out", o->out, "PNG file to write")->required();
      cmd.add_option("--metric", o->metric, "metrics.csv metric on the y axis")->capture_default_str();
      cmd.add_option("--title", o->plot.title, "title above the plot");
      cmd.add_flag("--separate", o->separate, "one curve per run instead of one per seed group");
      cmd.add_option("--width", o->plot.width, "image width in pixels")->check(CLI::Range(320, 8000))->capture_default_str();
      cmd.add_option("--height", o->plot.height, "image height in pixels")->check(CLI::Range(240, 8000))->capture_default_str();
      cmd.callback([o] {
        if (fs::path(o->out).extension() != ".png") throw std::invalid_argument(fmt::format("--out '{}' must end in .png", o->out));
        std::vector<qwm::RunCurve> curves;
        for (const auto& run : expand_run_folders(o->runs)) {
          curves.push_back(qwm::read_run_curve(run, o->metric));
          if (o->separate) curves.back().label = qwm::run_folder_name(run);
        }
        const auto groups = qwm::aggregate_curves(curves);
        o->plot.unit_range = o->metric.find("success") != std::string::npos;
        o->plot.y_label = o->metric;
        qwm::write_curves_png(groups, o->plot, o->out);
        fmt::print("{:<32} {:>5} {:>12} {:>16} {:>8}\n", "curve", "runs", "last step", "final (+-std)", "AUC");
        for (const auto& g : groups)
          fmt::print("{:<32} {:>5} {:>12} {:>9.3f} +-{:.3f} {:>8.3f}\n", g.label, g.run_dirs.size(), static_cast<int64_t>(g.steps.back()),
                     g.final_mean, g.final_std, g.auc);
        fmt::print("wrote {}\n", o->out);
      });
    });

}  // namespace
