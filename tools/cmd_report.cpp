// `qwm report --plan plans/<name>.yaml`: the plan's tables (markdown) and figures from the results
// store alone (qwm/results/report.h; docs/results.md "Reports").
#include <fmt/format.h>

#include <memory>
#include <string>

#include "models/atomic_file.h"
#include "qwm/results/report.h"
#include "tools/command_registry.h"

namespace {

struct ReportArgs {
  std::string store = "results", out;
  qwm::results::ReportOptions options;
};

qwm::cli::Command report_command(
    "report", "tables and figures of a plan from the results store: qwm report --plan plans/X.yaml [--out F.md] [--figures DIR]",
    [](CLI::App& cmd) {
      auto a = std::make_shared<ReportArgs>();
      cmd.add_option("--plan", a->options.plan_path, "the plan (plans/<name>.yaml)")->required();
      cmd.add_option("--store", a->store, "the results store")->capture_default_str();
      cmd.add_option("--out", a->out, "write the markdown here (default: standard output)");
      cmd.add_option("--figures", a->options.figures_dir, "write one PNG per task into this folder");
      cmd.add_option("--figures-link", a->options.figures_link, "the figures' folder as the markdown links it (default: --figures)");
      cmd.callback([a] {
        const auto plan = qwm::results::load_plan(a->options.plan_path);
        const auto markdown = qwm::results::report_markdown(plan, qwm::results::read_study(a->store, plan.study), a->options);
        if (a->out.empty()) fmt::print("{}", markdown);
        else qwm::write_file_atomically(a->out, markdown);
      });
    });

}  // namespace
