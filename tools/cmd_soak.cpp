// `qwm soak --task T --episodes N`: random-action episodes on one task, counting simulator
// instabilities, non-finite observations and MuJoCo warnings (envs/soak.h, docs/reliability.md).
// Exits non-zero when a non-finite value left the env: that is a bug, an instability is not.
#include <fmt/format.h>

#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <thread>

#include "envs/soak.h"
#include "envs/task_registry.h"
#include "tools/command_registry.h"

namespace {

struct SoakArgs {
  std::string task;
  qwm::envs::SoakOptions options;
  int horizon = 0;
  bool json = false;
};

void run_soak(const SoakArgs& args) {
  qwm::envs::EnvOptions env_options;
  env_options.horizon = args.horizon;
  qwm::envs::make_env(args.task, env_options);  // an unknown task fails here, with the valid names
  const auto report =
      qwm::envs::soak([&] { return qwm::envs::make_env(args.task, env_options); }, args.options);
  if (args.json) {
    std::cout << nlohmann::json{{"task", report.task},
                                {"episodes", report.episodes},
                                {"steps", report.steps},
                                {"seed", args.options.seed},
                                {"workers", args.options.workers},
                                {"instabilities", report.instabilities},
                                {"first_unstable_episode", report.first_unstable_episode},
                                {"nonfinite_observations", report.nonfinite_observations},
                                {"mujoco_warnings", report.mujoco_warnings},
                                {"successes", report.successes},
                                {"truncations", report.truncations},
                                {"seconds", report.seconds},
                                {"steps_per_second", report.steps / std::max(report.seconds, 1e-9)}}
                     .dump(2)
              << "\n";
  } else {
    fmt::print("soak {}: {} random-action episodes, {} steps in {:.1f} s ({:.0f} steps/s on {} workers)\n", report.task,
               report.episodes, report.steps, report.seconds, report.steps / std::max(report.seconds, 1e-9),
               args.options.workers);
    fmt::print("instabilities {} (first at episode {}), non-finite observations {}, MuJoCo warnings {}, "
               "successes {}, horizon reached {}\n",
               report.instabilities, report.first_unstable_episode, report.nonfinite_observations,
               report.mujoco_warnings, report.successes, report.truncations);
  }
  if (report.nonfinite_observations > 0)
    throw std::runtime_error(fmt::format("soak {}: {} observations held NaN or inf (replay with --seed {} --episodes 1 "
                                         "from the first unstable episode)",
                                         report.task, report.nonfinite_observations,
                                         args.options.seed + std::max<int64_t>(0, report.first_unstable_episode)));
}

qwm::cli::Command soak_command(
    "soak", "random-action episodes on a task: count instabilities, NaN observations and MuJoCo warnings",
    [](CLI::App& cmd) {
      auto args = std::make_shared<SoakArgs>();
      args->options.workers = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
      cmd.add_option("--task", args->task, qwm::envs::task_names_text())->required();
      cmd.add_option("--episodes", args->options.episodes, "episodes")
          ->check(CLI::Range(int64_t{1}, int64_t{100000000}))
          ->capture_default_str();
      cmd.add_option("--seed", args->options.seed, "episode e resets with seed + e")->capture_default_str();
      cmd.add_option("--workers", args->options.workers, "threads, one env each (default: the hardware threads)")
          ->check(CLI::Range(1, 256));
      cmd.add_option("--horizon", args->horizon, "episode length (0: the task default)")
          ->check(CLI::Range(0, 100000))
          ->capture_default_str();
      cmd.add_flag("--json", args->json, "print the report as JSON");
      cmd.callback([args] { run_soak(*args); });
    });

}  // namespace
