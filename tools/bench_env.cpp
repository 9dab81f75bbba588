// qwm bench env: simulation and rendering speed of the MuJoCo tasks (docs/performance.md,
// "Environments"): control steps/s of each task on one thread, VecEnv steps/s on all cores
// against the same VecEnv on one thread, and offscreen frames/s for two 128x128 cameras.
#ifdef QWM_BUILD_BENCH
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <chrono>
#include <iostream>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "envs/env.h"
#include "envs/render/offscreen_renderer.h"
#include "envs/vec_env.h"
#include "qwm/runtime.h"
#include "tools/command_registry.h"

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

struct BenchEnvOptions {
  std::vector<std::string> tasks;
  double seconds = 1.0;  // per measurement
  int vec_envs = 0;      // 0 = 2 per hardware thread
  std::string vec_task = "lift";
  int image_size = 128;
  bool json = false;
};

struct TaskSpeed {
  std::string name;
  double steps_per_s = 0, ms_per_step = 0;
  long steps = 0, resets = 0;
};

// Uniform random actions in [-1, 1]: the arm moves through its workspace, objects get touched,
// episodes end at the horizon (or on instability, which resets).
TaskSpeed time_task(const std::string& task, double seconds) {
  auto env = qwm::envs::make_env(task);
  std::mt19937_64 rng(0);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::vector<double> action(static_cast<size_t>(env->action_dim()));
  TaskSpeed speed;
  speed.name = task;
  env->reset(0);
  double stepping = 0;
  for (int warmup = 0; warmup < 5; ++warmup) {
    for (auto& a : action) a = uniform(rng);
    env->step(action);
  }
  while (stepping < seconds) {
    for (auto& a : action) a = uniform(rng);
    const auto start = Clock::now();
    const auto result = env->step(action);
    stepping += seconds_since(start);  // resets are not control steps: not timed
    ++speed.steps;
    if (result.terminated || result.truncated || result.unstable) {
      env->reset(static_cast<uint64_t>(++speed.resets));
    }
  }
  speed.steps_per_s = speed.steps / stepping;
  speed.ms_per_step = 1e3 * stepping / speed.steps;
  return speed;
}

struct VecSpeed {
  int num_envs = 0, threads = 0;
  double steps_per_s_one_thread = 0, steps_per_s_all_threads = 0, speedup = 0;
};

double time_vec_env(const std::string& task, int num_envs, int threads, double seconds) {
  qwm::envs::VecEnvOptions options;
  options.num_threads = threads;
  qwm::envs::VecEnv vec(task, num_envs, options);
  vec.reset(0);
  torch::manual_seed(0);
  for (int warmup = 0; warmup < 3; ++warmup) vec.step(torch::rand({num_envs, 7}) * 2 - 1);
  long env_steps = 0;
  const auto start = Clock::now();
  while (seconds_since(start) < seconds) {
    vec.step(torch::rand({num_envs, 7}) * 2 - 1);
    env_steps += num_envs;
  }
  return env_steps / seconds_since(start);
}

struct RenderSpeed {
  double fps = 0, fps_with_shadows = 0;
  int frames = 0;
};

// Frames/s for agentview + robot0_eye_in_hand at size x size, as an image-observation env
// renders them (no shadows, no multisampling), and with both on for comparison.
double time_render(qwm::envs::Env& env, int size, bool pretty, double seconds, int* frames_out) {
  qwm::envs::RenderOptions options;
  options.shadows = pretty;
  options.multisample = pretty;
  qwm::envs::OffscreenRenderer renderer(env.model(), size, size, options);
  const std::vector<std::string> cameras = {"agentview", "robot0_eye_in_hand"};
  renderer.render(env.data(), cameras);  // warm-up: GL state, texture upload
  int frames = 0;
  const auto start = Clock::now();
  while (seconds_since(start) < seconds) {
    frames += static_cast<int>(renderer.render(env.data(), cameras).size());
  }
  if (frames_out) *frames_out = frames;
  return frames / seconds_since(start);
}

void run_bench_env(BenchEnvOptions o) {
  if (o.tasks.empty())  // the MuJoCo tasks: reach1d has no simulator to time
    for (const auto& name : qwm::envs::env_names())
      if (name != "reach1d") o.tasks.push_back(name);
  std::vector<TaskSpeed> tasks;
  for (const auto& task : o.tasks) tasks.push_back(time_task(task, o.seconds));

  VecSpeed vec;
  vec.threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  vec.num_envs = o.vec_envs > 0 ? o.vec_envs : 2 * vec.threads;
  vec.steps_per_s_one_thread = time_vec_env(o.vec_task, vec.num_envs, 1, o.seconds);
  vec.steps_per_s_all_threads = time_vec_env(o.vec_task, vec.num_envs, vec.threads, o.seconds);
  vec.speedup = vec.steps_per_s_all_threads / vec.steps_per_s_one_thread;

  RenderSpeed render;
  {
    auto env = qwm::envs::make_env(o.vec_task);
    env->reset(0);
    render.fps = time_render(*env, o.image_size, false, o.seconds, &render.frames);
    render.fps_with_shadows = time_render(*env, o.image_size, true, o.seconds, nullptr);
  }

  if (o.json) {
    nlohmann::json out;
    out["blas"] = qwm::loaded_blas_library();
    out["hardware_threads"] = vec.threads;
    out["seconds_per_measurement"] = o.seconds;
    for (const auto& t : tasks) {
      out["tasks"].push_back({{"name", t.name}, {"steps_per_s", t.steps_per_s},
                              {"ms_per_step", t.ms_per_step}, {"steps", t.steps}});
    }
    out["vec_task"] = o.vec_task;
    out["vec_envs"] = vec.num_envs;
    out["vec_threads"] = vec.threads;
    out["vec_steps_per_s_one_thread"] = vec.steps_per_s_one_thread;
    out["vec_steps_per_s"] = vec.steps_per_s_all_threads;
    out["vec_speedup"] = vec.speedup;
    out["render_size"] = o.image_size;
    out["render_cameras"] = {"agentview", "robot0_eye_in_hand"};
    out["render_fps"] = render.fps;
    out["render_fps_with_shadows"] = render.fps_with_shadows;
    std::cout << out.dump(2) << "\n";
    return;
  }
  std::cout << fmt::format("bench env: {} hardware threads, {:.1f} s per measurement, random actions\n",
                           vec.threads, o.seconds);
  std::cout << "control steps/s on one thread (one step = 25 physics substeps = 1/20 s simulated):\n";
  for (const auto& t : tasks) {
    std::cout << fmt::format("  {:<10} {:>8.1f} steps/s  ({:.2f} ms/step, {:.1f}x real time)\n", t.name,
                             t.steps_per_s, t.ms_per_step, t.steps_per_s / 20.0);
  }
  std::cout << fmt::format(
      "VecEnv {} x {}: {:.1f} steps/s on {} threads vs {:.1f} on 1 thread = {:.2f}x\n", vec.num_envs,
      o.vec_task, vec.steps_per_s_all_threads, vec.threads, vec.steps_per_s_one_thread, vec.speedup);
  std::cout << fmt::format(
      "offscreen rendering (OSMesa) {}x{}, agentview + robot0_eye_in_hand: {:.1f} frames/s "
      "(with shadows + 4x multisampling: {:.1f} frames/s, {:.1f}x slower)\n",
      o.image_size, o.image_size, render.fps, render.fps_with_shadows,
      render.fps / render.fps_with_shadows);
}

qwm::cli::Command bench_env_command(
    "bench env", "time env control steps/s per task, VecEnv scaling and offscreen rendering frames/s",
    [](CLI::App& cmd) {
      auto o = std::make_shared<BenchEnvOptions>();
      cmd.add_option("--tasks", o->tasks, "tasks to time (default: all)")->delimiter(',');
      cmd.add_option("--seconds", o->seconds, "seconds per measurement")
          ->capture_default_str()
          ->check(CLI::Range(0.05, 600.0));
      cmd.add_option("--vec-envs", o->vec_envs, "envs in the VecEnv (default: 2 per hardware thread)")
          ->check(CLI::NonNegativeNumber);
      cmd.add_option("--vec-task", o->vec_task, "task for the VecEnv and rendering measurements")
          ->capture_default_str();
      cmd.add_option("--size", o->image_size, "rendered image size")->capture_default_str()->check(CLI::Range(8, 2048));
      cmd.add_flag("--json", o->json, "print JSON");
      cmd.callback([o] { run_bench_env(*o); });
    });

}  // namespace
#endif  // QWM_BUILD_BENCH
