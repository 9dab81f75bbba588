// `qwm train-wm`: pretrain the state-based world model on demonstrations, report its 1-step and
// open-loop errors on a held-out split, save it with its normalisation.
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "models/atomic_file.h"
#include "models/checkpoint.h"
#include "qwm/distributed.h"
#include "qwm/replay.h"
#include "qwm/run_config.h"
#include "qwm/run_folder.h"
#include "qwm/world_model_training.h"
#include "tools/command_registry.h"

namespace {

namespace fs = std::filesystem;

struct TrainWmArgs {
  std::string data, out;
  int64_t steps = -1;
  bool resume = false;
  std::vector<std::string> files, overrides;
};

void print_errors(int64_t step, double loss, const std::vector<qwm::HorizonError>& errors) {
  std::string line = fmt::format("step {:>7} loss {:.5f}", step, loss);
  for (const auto& e : errors)
    line += fmt::format(" | h{} train {:.4f} val {:.4f} (copy {:.4f})", e.horizon, e.train_mse, e.validation_mse,
                        e.validation_copy_mse);
  fmt::print("{}\n", line);
  std::fflush(stdout);
}

qwm::cli::Command train_wm_command("train-wm",
    "pretrain the world model: qwm train-wm --data F.hdf5 --out DIR [--steps N] [--resume] [--config F] [key=value]",
    [](CLI::App& cmd) {
      auto args = std::make_shared<TrainWmArgs>();
      cmd.add_option("--data", args->data, "Robomimic HDF5 demonstrations")->required();
      cmd.add_option("--out", args->out, "output folder (world_model.pt, report.json, config.yaml, checkpoint.pt)")->required();
      cmd.add_option("--steps", args->steps, "gradient steps (default world_model.steps)")->check(CLI::Range(int64_t{1}, int64_t{100000000}));
      cmd.add_flag("--resume", args->resume, "continue the training checkpointed in --out (its config.yaml)");
      cmd.add_option("--config", args->files, "YAML config file, repeatable (world_model.*, replay.obs_keys, replay.filter_key, seed)")->allow_extra_args(false);
      cmd.add_option("overrides", args->overrides, "key=value overrides");
      cmd.callback([args] {
        const fs::path out(args->out);
        // Data-parallel when launched as several processes (qwm launch, torchrun): rank 0 writes
        // every file and prints; the others only compute.
        const auto group = qwm::join_process_group_from_environment();
        const bool rank_zero = !group || group->rank() == 0;
        const auto folder = qwm::open_model_training_folder(args->out, args->resume, "train-wm", args->files);
        if (group) group->barrier();  // every rank has checked the folder before rank 0 writes to it
        auto config = qwm::load_run_config(folder.config_files, args->overrides);
        const auto demos = qwm::load_robomimic_demos(args->data, config.replay.filter_key, config.replay.obs_keys);
        qwm::WorldModelTrainingOptions options;
        options.model = config.world_model.model;
        options.steps = args->steps > 0 ? args->steps : config.world_model.steps;
        options.batch = config.world_model.batch;
        options.lr = config.world_model.lr;
        options.validation_fraction = config.world_model.validation_fraction;
        options.eval_every = config.world_model.eval_every;
        options.checkpoint_every = config.world_model.checkpoint_every;
        options.seed = static_cast<uint64_t>(config.seed);
        options.device = config.device;
        options.bucket_kb = config.world_model.bucket_kb;
        qwm::WorldModelReport report;
        if (!rank_zero) {
          qwm::train_world_model(demos, options, report, {}, {folder.checkpoint, args->resume}, group.get());
          return;
        }
        fs::create_directories(out);
        if (!args->resume) qwm::write_file_atomically(folder.saved_config, qwm::dump_run_config(config, true));
        fmt::print("{} demos, {} transitions, state {} action {}; {} steps{}; errors are MSE per dim in units of the "
                   "state std, open loop over h steps (copy = predicting no motion)\n",
                   demos.episode_starts.size(), demos.transitions.size(), demos.state_dim(), demos.action_dim(),
                   options.steps,
                   group ? fmt::format(" on {} processes, {} rows each per step", group->world_size(), options.batch) : "");
        auto model = qwm::train_world_model(demos, options, report, print_errors, {folder.checkpoint, args->resume},
                                            group.get());
        const auto model_path = (out / "world_model.pt").string();
        qwm::models::save_model(model, model_path);
        nlohmann::json json;
        json["data"] = args->data;
        json["steps"] = options.steps;
        json["train_demos"] = report.train_demos;
        json["validation_demos"] = report.validation_demos;
        json["train_transitions"] = report.train_transitions;
        json["validation_transitions"] = report.validation_transitions;
        json["final_loss"] = report.final_loss;
        json["processes"] = report.world_size;
        json["step_seconds"] = report.step_seconds;
        json["all_reduce_seconds"] = report.all_reduce_seconds;
        json["gradient_buckets"] = report.buckets;
        for (const auto& e : report.errors)
          json["errors"].push_back({{"horizon", e.horizon},
                                    {"train_mse", e.train_mse},
                                    {"validation_mse", e.validation_mse},
                                    {"train_copy_mse", e.train_copy_mse},
                                    {"validation_copy_mse", e.validation_copy_mse},
                                    {"validation_windows", e.validation_windows}});
        qwm::write_file_atomically((out / "report.json").string(), json.dump(2) + "\n");
        fmt::print("saved {} (set world_model.path={} to search with it)\n", model_path, model_path);
      });
    });

}  // namespace
