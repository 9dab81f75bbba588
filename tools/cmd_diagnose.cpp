// `qwm diagnose`: every decision of a run's checkpoint over evaluation episodes, with what the
// search saw and what really happened (qwm/diagnostics.h, docs/search.md "When the search hurts").
#include <fmt/format.h>

#include <memory>
#include <string>

#include "qwm/diagnostics.h"
#include "tools/command_registry.h"

namespace {

struct DiagnoseCommand {
  std::string run, out, search = "on";
  std::vector<std::string> overrides;
  qwm::DiagnoseOptions options;
};

qwm::cli::Command diagnose_command(
    "diagnose",
    "per-decision search diagnostics of a run: qwm diagnose --run DIR --out DIR [--episodes 20] [--search on|off]",
    [](CLI::App& cmd) {
      auto o = std::make_shared<DiagnoseCommand>();
      o->options.eval.episodes = 20;
      cmd.add_option("--run", o->run, "run folder (runs/<name>)")->required();
      cmd.add_option("--out", o->out, "folder for summary.json, decisions.jsonl and margin.png")->required();
      cmd.add_option("--episodes", o->options.eval.episodes, "episodes (fixed seeds, as qwm eval)")
          ->check(CLI::Range(1, 100000));
      cmd.add_option("--parallel", o->options.eval.parallel, "episodes stepped together")->check(CLI::Range(1, 1000));
      cmd.add_option("--seed", o->options.eval.seed, "first episode seed");
      cmd.add_option("--search", o->search, "on (default) | off: diagnose the policy alone")
          ->check(CLI::IsMember({"on", "off"}));
      cmd.add_option("--wm-depth", o->options.wm_depth, "world-model error horizons 1..D (0: the search depth)")
          ->check(CLI::Range(0, 64));
      cmd.add_option("overrides", o->overrides, "key=value overrides of the run's config");
      cmd.callback([o] {
        const auto report = qwm::diagnose_run(o->run, o->search, o->overrides, o->options);
        qwm::write_diagnosis(report, o->options, o->out);
        const auto summary = report.summary(o->options);
        fmt::print("success {}/{} = {:.3f}; {} decisions, override rate {:.3f}; overestimation on overrides {:.3f}, "
                   "on kept {:.3f}\n",
                   report.eval.successes, report.eval.episodes, report.eval.success_rate,
                   summary["decisions"].get<size_t>(), summary["override_rate"].get<double>(),
                   summary["overestimation"]["overrides"].get<double>(), summary["overestimation"]["kept"].get<double>());
        for (const auto& flag : summary["flags"]) fmt::print("flag: {}\n", flag.get<std::string>());
        fmt::print("wrote {}/summary.json, decisions.jsonl, margin.png\n", o->out);
      });
    });

}  // namespace
