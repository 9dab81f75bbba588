// qwm bench pixel: the speed of learning from pixels at 64 and 128 px (docs/performance.md, "From
// pixels"): offscreen rendering of a pixel task's two cameras, the encoder's forward rows/s, pixel
// agent updates/s (the pixel cpu profile's agent, batch and UTD), and env steps/s of a short pixel
// EXPO run with training included (the profile, updates from the first step on).
#ifdef QWM_BUILD_BENCH
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "envs/env.h"
#include "qwm/pixel_agent.h"
#include "qwm/pixel_trainer.h"
#include "qwm/run_config.h"
#include "tools/command_registry.h"

namespace {

struct BenchPixelOptions {
  bool json = false;
  std::vector<int> sizes{64, 128};
  double seconds = 3.0;    // per render / encoder / update measurement
  int64_t env_steps = 200;  // of the training measurement
  std::vector<std::string> configs{"configs/expo-pixel/libero_28.yaml", "configs/profiles/pixel-cpu.yaml"};
};

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Repeats `work` (which returns how many items it did) for about `seconds`; items per second.
template <class Work>
double rate(double seconds, Work work) {
  work();  // warm-up: allocations, GL state
  const auto start = std::chrono::steady_clock::now();
  double items = 0;
  do items += work(); while (seconds_since(start) < seconds);
  return items / seconds_since(start);
}

nlohmann::json bench_size(const BenchPixelOptions& o, int size) {
  qwm::RunConfig config = qwm::load_run_config(o.configs, {fmt::format("pixel.image_size={}", size)});
  auto env = qwm::make_pixel_env(config);
  env->reset(0);
  nlohmann::json out;
  out["render_fps"] = rate(o.seconds, [&] {  // frames: one observation renders both cameras
    env->observe();
    return 2.0;
  });
  const auto obs = qwm::pixel_observation(env->observe(), config.pixel);
  const int64_t proprio_dim = obs.proprio.size(1);
  qwm::PixelAgent agent(config, proprio_dim, env->action_dim());

  // A replay with a few hundred real frames; updates and encoder rows draw from it.
  qwm::PixelReplayBuffer replay(qwm::pixel_replay_spec(config.pixel, proprio_dim, 7), 1000, 0.0);
  replay.begin_episode(0, obs);
  for (int t = 0; t < 300; ++t) {
    auto step = env->step(std::vector<double>(7, 0.0));
    replay.add_step(0, torch::zeros({7}), 0.0, false, qwm::pixel_observation(step.obs, config.pixel));
    if (step.truncated) replay.begin_episode(0, qwm::pixel_observation(env->reset(t), config.pixel));
  }
  const auto rows = replay.sample(256, 1, agent.generator());
  out["encoder_rows_per_s"] = rate(o.seconds, [&] {
    c10::InferenceMode guard;
    agent.encoder()->eval();
    agent.encoder()->forward(rows.obs);
    return 256.0;
  });
  const int64_t utd = config.train.utd, batch = config.train.batch;
  out["pixel_updates_per_s"] = rate(o.seconds, [&] {
    agent.update(replay.sample(batch, utd, agent.generator()), utd);
    return static_cast<double>(utd);
  });

  // A short run of the profile, learning from the first step.
  const auto runs = std::filesystem::temp_directory_path() / fmt::format("qwm-bench-pixel-{}", ::getpid());
  auto run_config = qwm::load_run_config(
      o.configs, {fmt::format("pixel.image_size={}", size), fmt::format("train.env_steps={}", o.env_steps),
                  "train.start_steps=1", "train.eval_every=0", "train.eval_episodes=1", "train.progress=false",
                  "train.checkpoint_every=0", fmt::format("train.horizon={}", o.env_steps),
                  "runs_dir=" + runs.string(), fmt::format("name=s{}", size)});
  run_config.replay.offline_data.clear();  // online only: the speed does not depend on the demos
  // The final evaluation episode and checkpoint are outside the steps: time the loop by metrics.
  run_config.train.log_every = o.env_steps;
  const auto summary = qwm::train_pixel(run_config);
  double loop_seconds = 0;
  for (const auto& row : qwm::read_metrics(summary.run_dir))
    if (row.metric == "wall_seconds") loop_seconds = row.value;
  out["env_steps_per_s"] = static_cast<double>(o.env_steps) / loop_seconds;
  out["utd"] = utd;
  out["batch"] = batch;
  std::filesystem::remove_all(runs);
  return out;
}

void run_bench_pixel(const BenchPixelOptions& o) {
  nlohmann::json result;
  result["task"] = qwm::load_run_config(o.configs, {}).task;
  result["threads"] = torch::get_num_threads();
  for (int size : o.sizes) result["by_size"][std::to_string(size)] = bench_size(o, size);
  if (o.json) {
    std::cout << result.dump(2) << "\n";
    return;
  }
  std::cout << fmt::format("bench pixel: {}, {} LibTorch threads, pixel cpu profile\n",
                           result["task"].get<std::string>(), torch::get_num_threads());
  for (const auto& [size, r] : result["by_size"].items()) {
    std::cout << fmt::format(
        "  {:>3} px: render {:.0f} frames/s | encoder {:.0f} rows/s | updates {:.1f}/s (batch {}, utd {}) | "
        "training {:.1f} env steps/s\n",
        size, r["render_fps"].get<double>(), r["encoder_rows_per_s"].get<double>(), r["pixel_updates_per_s"].get<double>(),
        r["batch"].get<int64_t>(), r["utd"].get<int64_t>(), r["env_steps_per_s"].get<double>());
  }
}

qwm::cli::Command bench_pixel_command(
    "bench pixel", "time rendering, the pixel encoder, pixel agent updates and pixel EXPO training at 64 and 128 px",
    [](CLI::App& cmd) {
      auto o = std::make_shared<BenchPixelOptions>();
      cmd.add_option("--sizes", o->sizes, "image sizes")->delimiter(',')->capture_default_str();
      cmd.add_option("--seconds", o->seconds, "seconds per measurement")
          ->capture_default_str()
          ->check(CLI::Range(0.05, 600.0));
      cmd.add_option("--env-steps", o->env_steps, "env steps of the training measurement")
          ->capture_default_str()
          ->check(CLI::Range(10, 100000));
      cmd.add_option("--config", o->configs, "the run configs (default: expo-pixel libero_28 + pixel-cpu)");
      cmd.add_flag("--json", o->json, "print one JSON object");
      cmd.callback([o] { run_bench_pixel(*o); });
    });

}  // namespace
#endif  // QWM_BUILD_BENCH
