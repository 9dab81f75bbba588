// `qwm render --task T --out F.png`: a picture of a task's scene right after reset, from one or
// more cameras side by side (a pixel task shows both of its observation cameras by default).
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <iostream>
#include <memory>

#include "envs/env.h"
#include "envs/task_registry.h"
#include "envs/render/offscreen_renderer.h"
#include "envs/render/video_writer.h"
#include "tools/command_registry.h"

namespace {

struct RenderCommandOptions {
  std::string task, out;
  std::vector<std::string> cameras;
  int width = 512, height = 0;
  uint64_t seed = 0;
  bool fast = false;
};

void run_render(const RenderCommandOptions& o) {
  auto env = qwm::envs::make_env(o.task);
  env->reset(o.seed);
  const int height = o.height > 0 ? o.height : o.width;
  // Pictures for people: shadows and multisampling on unless --fast (observation cameras
  // render without them).
  qwm::envs::RenderOptions render_options;
  render_options.shadows = !o.fast;
  render_options.multisample = !o.fast;
  qwm::envs::OffscreenRenderer renderer(env->model(), o.width, height, render_options);
  std::vector<std::string> cameras = o.cameras;
  if (cameras.empty()) cameras = env->pixel_cameras();
  if (cameras.empty()) cameras = {"agentview"};
  const auto tiled = qwm::envs::side_by_side(renderer.render(env->data(), cameras));  // left to right
  qwm::envs::write_png(o.out, tiled);
  std::cout << fmt::format("wrote {} ({}x{}, task {}, cameras {}, seed {})\n", o.out, tiled.width,
                           height, o.task, fmt::join(cameras, ","), o.seed);
}

qwm::cli::Command render_command(
    "render", "render a picture (PNG) of a task's scene at reset, headless (OSMesa)",
    [](CLI::App& cmd) {
      auto options = std::make_shared<RenderCommandOptions>();
      cmd.add_option("--task", options->task,
                     qwm::envs::task_names_text([](const qwm::envs::TaskEntry& t) { return t.suite != qwm::envs::TaskSuite::toy; }))
          ->required();
      cmd.add_option("--camera", options->cameras,
                     "camera of the scene (agentview, robot0_eye_in_hand, frontview, ...) or 'free'; "
                     "repeat for several side by side (default: a pixel task's two cameras, else agentview)");
      cmd.add_option("--size", options->width, "image width in pixels")
          ->capture_default_str()
          ->check(CLI::Range(1, 8192));
      cmd.add_option("--height", options->height, "image height (default: the width)")
          ->check(CLI::Range(1, 8192));
      cmd.add_option("--seed", options->seed, "reset seed (object placement, joint noise)")
          ->capture_default_str();
      cmd.add_flag("--fast", options->fast, "no shadows or multisampling (as observation cameras)");
      cmd.add_option("--out", options->out, "output PNG file")->required();
      cmd.callback([options] { run_render(*options); });
    });

}  // namespace
