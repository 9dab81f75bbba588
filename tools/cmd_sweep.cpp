// `qwm sweep --plan plans/<name>.yaml`: runs a plan's cells that the results store lacks, resuming
// those with a checkpoint, until done or a deadline (qwm/results/sweep.h; docs/results.md "Sweeps").
#include <fmt/format.h>

#include <memory>
#include <stdexcept>
#include <string>

#include "qwm/results/sweep.h"
#include "tools/command_registry.h"

namespace {

// "150m", "2h", "90s" or a plain number of minutes -> seconds.
double parse_duration(const std::string& text) {
  size_t used = 0;
  double value = 0;
  try {
    value = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  const std::string unit = text.substr(used);
  const double scale = unit.empty() || unit == "m" ? 60 : unit == "h" ? 3600 : unit == "s" ? 1 : -1;
  if (used == 0 || scale < 0 || !(value > 0))
    throw std::invalid_argument(fmt::format("--stop-after '{}': give a positive duration such as 150m, 2h or 90s", text));
  return value * scale;
}

qwm::cli::Command sweep_command(
    "sweep", "run a plan's missing cells into the results store: qwm sweep --plan plans/X.yaml [--slots N] [--threads T] [--stop-after 150m]",
    [](CLI::App& cmd) {
      auto o = std::make_shared<qwm::results::SweepOptions>();
      auto stop_after = std::make_shared<std::string>();
      cmd.add_option("--plan", o->plan_path, "the plan (plans/<name>.yaml)")->required();
      cmd.add_option("--slots", o->slots, "cells at once")->check(CLI::Range(1, 64))->capture_default_str();
      cmd.add_option("--threads", o->threads, "LibTorch threads of each cell")->check(CLI::Range(1, 256))->capture_default_str();
      cmd.add_option("--stop-after", *stop_after,
                     "deadline from now (150m, 2h): start only cells expected to finish before it; at it, running "
                     "trainings checkpoint and stop");
      cmd.add_option("--grace", o->grace_seconds, "seconds between the deadline's SIGTERM and SIGKILL")
          ->check(CLI::Range(1.0, 86400.0))->capture_default_str();
      cmd.add_option("--store", o->store, "the results store")->capture_default_str();
      cmd.add_option("--runs", o->runs_root, "run folders go to <runs>/<study>/")->capture_default_str();
      cmd.add_flag("--dry-run", o->dry_run, "print each cell's state (done, resume, to run) and stop");
      cmd.callback([o, stop_after] {
        if (!stop_after->empty()) o->stop_after_seconds = parse_duration(*stop_after);
        const auto s = qwm::results::run_sweep(*o);
        fmt::print("{} cells: {} done before, {} finished now, {} failed, {} left\n", s.cells, s.done_before, s.finished,
                   s.failed, s.left);
        if (s.failed > 0) std::exit(1);
      });
    });

}  // namespace
