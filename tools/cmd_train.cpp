// `qwm train`: online training of RLPD / EXPO, with or without world-model search.
#include <fmt/format.h>

#include <memory>
#include <string>
#include <vector>

#include "envs/pixel_tasks.h"
#include "qwm/distributed.h"
#include "qwm/pixel_trainer.h"
#include "qwm/run_config.h"
#include "qwm/runtime.h"
#include "qwm/trainer.h"
#include "tools/command_registry.h"

namespace {

struct TrainArgs {
  std::vector<std::string> files, overrides;
  std::string resume;
};

qwm::cli::Command train_command("train", "train an agent online: qwm train --config F [key=value]... | --resume runs/<name>",
    [](CLI::App& cmd) {
      auto args = std::make_shared<TrainArgs>();
      cmd.add_option("--config", args->files, "YAML config file (repeat: merged left to right)")->allow_extra_args(false);
      cmd.add_option("--resume", args->resume, "continue the run in this folder (its config.yaml, then key=value)");
      cmd.add_option("overrides", args->overrides, "key=value overrides (e.g. train.env_steps=200000)");
      cmd.callback([args] {
        qwm::TrainOptions options;
        qwm::RunConfig config;
        if (!args->resume.empty()) {
          if (!args->files.empty())
            throw std::invalid_argument("--resume takes the run's own config.yaml: drop --config (key=value still works)");
          config = qwm::load_run_config_for_resume(args->resume, args->overrides);
          options.resume = true;
        } else {
          config = qwm::load_run_config(args->files, args->overrides);
        }
        if (config.threads > 0) qwm::set_thread_count(static_cast<int>(config.threads));
        const bool pixels = qwm::envs::is_pixel_task(config.task);
        // Actors wait for the learner through its evaluations and checkpoints: a longer default
        // timeout than train-wm's (a peer that dies is still noticed at once).
        const auto group = qwm::join_process_group_from_environment(1800);
        if (group && pixels) throw std::invalid_argument("pixel tasks train as one process: unset WORLD_SIZE");
        options.group = group.get();
        if (group && group->rank() > 0) {
          const auto summary = qwm::train(config, options);
          fmt::print("actor rank {}: {} env steps sent to rank 0\n", group->rank(), summary.env_steps);
          return;
        }
        fmt::print("run {} | task {} | agent {} | search.at {} | seed {} | threads {}{}\n", config.run_name(),
                   config.task, config.agent, qwm::to_string(config.search.at), config.seed, qwm::thread_count(),
                   group ? fmt::format(" | learner and {} actor processes", group->world_size() - 1) : "");
        if (!pixels && !group) qwm::stop_on_signals();  // SIGTERM: checkpoint at the next episode end, then stop
        const auto summary = pixels ? qwm::train_pixel(config, options) : qwm::train(config, options);
        if (summary.stopped) {
          fmt::print("stopped: {} env steps, {} updates, {} episodes, checkpointed -> resume with qwm train --resume {}\n",
                     summary.env_steps, summary.updates, summary.episodes, summary.run_dir);
          return;
        }
        fmt::print("done: {} env steps, {} updates, {} episodes -> {}\n", summary.env_steps, summary.updates,
                   summary.episodes, summary.run_dir);
        if (summary.last_eval)
          fmt::print("last evaluation: success {:.3f} (95% Wilson [{:.3f}, {:.3f}]) over {} episodes\n",
                     summary.last_eval->success_rate, summary.last_eval->wilson_low, summary.last_eval->wilson_high,
                     summary.last_eval->episodes);
      });
    });

}  // namespace
