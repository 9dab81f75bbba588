// `qwm eval`: success rate of a run's checkpoint with a 95 % Wilson interval.
#include <fmt/format.h>

#include <memory>
#include <string>

#include "qwm/trainer.h"
#include "tools/command_registry.h"

namespace {

qwm::cli::Command eval_command("eval", "evaluate a run: qwm eval --run DIR [--episodes 50] [--search on|off] [--video DIR]",
    [](CLI::App& cmd) {
      auto run = std::make_shared<std::string>();
      auto options = std::make_shared<qwm::EvalRunOptions>();
      cmd.add_option("--run", *run, "run folder (runs/<name>)")->required();
      cmd.add_option("--episodes", options->eval.episodes, "episodes (fixed seeds)")->check(CLI::Range(1, 100000));
      cmd.add_option("--parallel", options->eval.parallel, "episodes stepped together")->check(CLI::Range(1, 1000));
      cmd.add_option("--search", options->search, "on | off (default: the run's search.at)")
          ->check(CLI::IsMember({"on", "off"}));
      cmd.add_option("--video", options->eval.video_dir, "write one MP4 per episode into this folder");
      cmd.add_option("--seed", options->eval.seed, "first episode seed");
      cmd.add_option("overrides", options->overrides, "key=value overrides of the run's config");
      cmd.callback([run, options] {
        const auto result = qwm::evaluate_run(*run, *options);
        fmt::print("success {}/{} = {:.3f} (95% Wilson [{:.3f}, {:.3f}]), mean length {:.1f}\n", result.successes,
                   result.episodes, result.success_rate, result.wilson_low, result.wilson_high, result.mean_length);
      });
    });

}  // namespace
