// `qwm train-vwm`: train the video world model of a pixel task on its LIBERO-layout demos
// (autoencoders, then the denoiser), score it on held-out demos against copying the frame, and
// leave the model, report.json, predictions.png and rollout.mp4 in the output folder.
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "envs/dataset/libero_dataset.h"
#include "envs/pixel_tasks.h"
#include "envs/tasks/libero_language.h"
#include "models/atomic_file.h"
#include "models/checkpoint.h"
#include "qwm/distributed.h"
#include "qwm/pixel_trainer.h"
#include "qwm/progress_printer.h"
#include "qwm/run_config.h"
#include "qwm/run_folder.h"
#include "qwm/video_world_model_report.h"
#include "qwm/video_world_model_training.h"
#include "tools/command_registry.h"

namespace fs = std::filesystem;

namespace {

struct TrainVwmArgs {
  std::string data, out;
  int64_t steps = -1;
  bool resume = false;
  std::vector<std::string> files, overrides;
};

// The pixel task whose instruction the file holds.
std::string task_of(const std::string& path) {
  qwm::envs::dataset::LiberoReader reader(path);
  for (const auto& info : qwm::envs::pixel_tasks())
    if (info.instruction == reader.instruction()) return info.task;
  throw std::invalid_argument(fmt::format("'{}' holds demos of \"{}\", which is none of the pixel tasks", path,
                                          reader.instruction()));
}

// The progress line on stderr (rate and ETA; qwm/progress_printer.h), one line per evaluation on stdout.
class VwmProgress {
 public:
  void operator()(const qwm::VideoTrainingProgress& p) {
    const auto now = std::chrono::steady_clock::now();
    if (p.stage != stage_) {
      stage_ = p.stage;
      started_ = now;
      first_step_ = p.step;
    }
    const double seconds = std::chrono::duration<double>(now - started_).count();
    const double rate = seconds > 0 ? static_cast<double>(p.step - first_step_) / seconds : 0;
    if (p.stage != "done")
      printer_.print(fmt::format("{:<11} {:>6}/{:<6} loss {:.5f}  {:.1f} steps/s  ETA {:.0f} s", p.stage, p.step, p.total,
                                 p.loss, rate, rate > 0 ? static_cast<double>(p.total - p.step) / rate : 0.0));
    if (p.quality != nullptr) {
      std::string line = fmt::format("\n{} at step {} (PSNR of stream s, horizon h):",
                                     p.stage == "done" ? "held-out, final" : "held-out", p.step);
      for (size_t k = 0; k < p.quality->streams.size(); ++k)
        for (const auto& [h, psnr] : p.quality->streams[k].psnr)
          line += fmt::format(" s{} h{} {:.2f} dB (copy {:.2f})", k, h, psnr, p.quality->streams[k].copy_psnr.at(h));
      fmt::print("{}\n", line);
      std::fflush(stdout);
    }
  }

 private:
  std::string stage_;
  std::chrono::steady_clock::time_point started_;
  int64_t first_step_ = 0;
  qwm::ProgressPrinter printer_;
};

qwm::cli::Command train_vwm_command("train-vwm",
    "train the video world model: qwm train-vwm --data F.hdf5 --out DIR [--steps N] [--resume] [--config F] [key=value]",
    [](CLI::App& cmd) {
      auto args = std::make_shared<TrainVwmArgs>();
      cmd.add_option("--data", args->data, "LIBERO-layout HDF5 demonstrations of a pixel task")->required();
      cmd.add_option("--out", args->out, "output folder (video_world_model.pt, report.json, predictions.png, rollout.mp4)")
          ->required();
      cmd.add_option("--steps", args->steps, "denoiser steps (default video_world_model.steps)")
          ->check(CLI::Range(int64_t{1}, int64_t{100000000}));
      cmd.add_flag("--resume", args->resume, "continue the training checkpointed in --out (its config.yaml)");
      cmd.add_option("--config", args->files, "YAML config file, repeatable (pixel.*, video_world_model.*, seed)")
          ->allow_extra_args(false);
      cmd.add_option("overrides", args->overrides, "key=value overrides");
      cmd.callback([args] {
        const fs::path out(args->out);
        // Several processes: rank 0's evaluations and pictures can keep the others waiting for minutes.
        const auto group = qwm::join_process_group_from_environment(1800);
        const bool rank_zero = !group || group->rank() == 0;
        const auto folder = qwm::open_model_training_folder(args->out, args->resume, "train-vwm", args->files);
        if (group) group->barrier();  // every rank has checked the folder before rank 0 writes to it
        auto config = qwm::load_run_config(folder.config_files, args->overrides);
        if (args->steps > 0) config.video_world_model.training.steps = args->steps;
        config.task = task_of(args->data);
        auto options = config.video_world_model.training;
        options.seed = static_cast<uint64_t>(config.seed);
        std::optional<qwm::VideoShard> shard;  // several processes: this rank's demos only
        std::vector<int64_t> demos_here;
        if (group) {
          const auto file_demos = static_cast<int64_t>(qwm::envs::dataset::LiberoReader(args->data).demo_names().size());
          shard.emplace();
          shard->group = group.get();
          shard->whole = qwm::split_video_demos(file_demos, options.validation_fraction, options.seed + 1);
          demos_here = qwm::demos_of_rank(shard->whole, group->rank(), group->world_size());
          const auto training_here =
              static_cast<int64_t>(demos_here.size()) - (rank_zero ? static_cast<int64_t>(shard->whole.validation.size()) : 0);
          for (int64_t i = 0; i < static_cast<int64_t>(demos_here.size()); ++i)
            (i < training_here ? shard->local.train : shard->local.validation).push_back(i);
        }
        const auto demos = qwm::load_libero_pixel_demos(args->data, config.task, config.pixel, demos_here);
        const auto frames = qwm::video_frames_from_demos(demos);
        options.model.cameras = config.pixel.cameras;
        options.model.autoencoder.image_size = config.pixel.image_size;
        options.model.vocab_size =
            config.pixel.instruction ? static_cast<int64_t>(qwm::envs::tasks::instruction_vocabulary().size()) + 1 : 0;
        if (!rank_zero) {
          qwm::VideoTrainingReport report;
          qwm::train_video_world_model(frames, options, folder.checkpoint, args->resume, report, {}, &*shard);
          return;
        }
        fs::create_directories(out);
        if (!args->resume) qwm::write_file_atomically(folder.saved_config, qwm::dump_run_config(config, true));
        fmt::print("{}: {} demos, {} frames of {} px, {} cameras; {} autoencoder + {} denoiser steps{}\n", config.task,
                   frames.demo_starts.size(), frames.frames(), config.pixel.image_size, frames.images.size(),
                   options.autoencoder_steps, options.steps,
                   group ? fmt::format(" (rank 0's shard; {} processes, {} rows each per step)", group->world_size(),
                                       options.batch)
                         : "");
        qwm::VideoTrainingReport report;
        VwmProgress progress;
        auto model = qwm::train_video_world_model(frames, options, folder.checkpoint, args->resume, report,
                                                  std::ref(progress), shard ? &*shard : nullptr);
        const auto model_path = (out / "video_world_model.pt").string();
        qwm::models::save_model(model, model_path);
        qwm::write_file_atomically((out / "report.json").string(),
                                   qwm::video_report_json(report, options.model.cameras).dump(2) + "\n");
        const auto latents = qwm::encode_frames(model, frames);
        std::vector<int64_t> shown;  // six held-out frames spread over the scored windows
        for (size_t i = 0; i < 6 && i < report.validation_starts.size(); ++i)
          shown.push_back(report.validation_starts[i * report.validation_starts.size() / 6]);
        qwm::write_prediction_picture(model, frames, latents, shown, config.video_world_model.picture_samples,
                                      options.seed + 3, (out / "predictions.png").string());
        int64_t demo = 0;  // the demo of the first scored window
        while (demo + 1 < static_cast<int64_t>(frames.demo_starts.size()) &&
               frames.demo_starts[demo + 1] <= report.validation_starts.front())
          ++demo;
        qwm::write_rollout_video(model, frames, latents, demo, 200, options.seed + 4, (out / "rollout.mp4").string());
        fmt::print("saved {}, report.json, predictions.png, rollout.mp4 ({:.0f} s)\n", model_path, report.seconds);
      });
    });

}  // namespace
