// `qwm playback --data F --demo N --out x.mp4`: one demo of a Robomimic or LIBERO file as a video,
// re-rendered from its MuJoCo states or made of its stored camera frames (docs/datasets.md,
// "Playback"; what robomimic's playback_dataset.py does).
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <cmath>
#include <functional>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>

#include "envs/dataset/hdf5_dataset.h"
#include "envs/dataset/libero_dataset.h"
#include "envs/env.h"
#include "envs/mujoco_util.h"
#include "envs/render/offscreen_renderer.h"
#include "envs/render/video_writer.h"
#include "tools/command_registry.h"

namespace {

namespace ds = qwm::envs::dataset;
using qwm::envs::Image;

struct PlaybackOptions {
  std::string data, demo, out, task, frames = "states";
  std::vector<std::string> cameras;
  int size = 256;
  double fps = 20;
};

// The demo --demo names ("7" is demo_7), which must be one of the file's.
std::string demo_name(const ds::DatasetReader& reader, const std::string& demo) {
  const std::string name = ds::demo_name_of(demo);
  for (const auto& known : reader.demo_names())
    if (known == name) return name;
  throw std::invalid_argument(fmt::format("{}: no demo '{}' (it has {} demos, {} to {})", reader.path(), name,
                                          reader.demo_names().size(), reader.demo_names().front(),
                                          reader.demo_names().back()));
}

// The task the file was recorded on: --task, else what its env_args name.
std::string task_of_file(const ds::DatasetReader& reader, const std::string& given) {
  if (!given.empty()) return given;
  const auto args = nlohmann::json::parse(reader.env_args_json().empty() ? "{}" : reader.env_args_json(), nullptr, false);
  if (args.is_object() && args.contains("qwm") && args["qwm"].contains("task") && args["qwm"]["task"].is_string())
    return args["qwm"]["task"];
  const std::string env_name = args.is_object() && args.value("env_name", nlohmann::json()).is_string() ? args["env_name"].get<std::string>() : "";
  const auto task = qwm::envs::task_of_env_name(env_name);
  if (task.empty())
    throw std::invalid_argument(fmt::format("{}: its env_args name no task of ours (env_name '{}'): give --task", reader.path(), env_name));
  return task;
}

// The scene a demo's states are rendered in: the demo's own model_file when it compiles (per-episode
// changes such as Lift's cube size included), else the task's.
std::shared_ptr<const mjModel> scene_of(const ds::Demo& demo, const ds::DatasetReader& reader, const std::string& task,
                                        std::unique_ptr<qwm::envs::Env>& env) {
  qwm::envs::install_mujoco_handlers();
  std::string failure;
  if (!demo.model_file.empty()) {
    try {
      return qwm::envs::compile_model(demo.model_file);
    } catch (const std::exception& e) {
      failure = e.what();
    }
  }
  const auto resolved = task_of_file(reader, task);
  if (!failure.empty())
    std::cerr << fmt::format("{} {}: its model_file does not compile here ({}); rendering in task {}'s scene\n",
                             reader.path(), demo.name, failure, resolved);
  env = qwm::envs::make_env(resolved);
  env->reset(0);
  return {env->model(), [](const mjModel*) {}};  // owned by `env`
}

using WriteFrame = std::function<void(const Image&)>;

int play_states(const ds::DatasetReader& reader, const std::string& name, const PlaybackOptions& o,
                const WriteFrame& write) {
  ds::ReadOptions no_obs;
  no_obs.obs = no_obs.next_obs = false;
  const auto demo = reader.read_demo(name, no_obs);
  if (demo.states.rows() == 0)
    throw std::invalid_argument(fmt::format("{} {}: no states to re-render (--frames stored plays its camera frames)", reader.path(), name));
  std::unique_ptr<qwm::envs::Env> env;
  const auto model = scene_of(demo, reader, o.task, env);
  const mjModel* m = model.get();
  const std::size_t width = 1 + static_cast<std::size_t>(m->nq + m->nv);
  if (demo.states.row_size() != width)
    throw std::invalid_argument(fmt::format("{} {}: states {} do not fit the scene ({} values a row: time, {} qpos, {} qvel)",
                                            reader.path(), name, demo.states.shape_string(), width, m->nq, m->nv));
  qwm::envs::DataPtr data(mj_makeData(m));
  mjData* d = data.get();
  qwm::envs::OffscreenRenderer renderer(m, o.size, o.size);
  for (std::size_t t = 0; t < demo.states.rows(); ++t) {
    const auto row = demo.states.row(t);
    for (double value : row)
      if (!std::isfinite(value)) throw std::invalid_argument(fmt::format("{} {}: states row {} is not finite", reader.path(), name, t));
    qwm::envs::set_states_row(m, d, row.data());
    write(qwm::envs::side_by_side(renderer.render(d, o.cameras)));
  }
  return static_cast<int>(demo.states.rows());
}

// One stored frame [1, H, W, C] uint8 as an Image.
Image to_image(const ds::Array& rows) {
  Image image;
  image.height = static_cast<int>(rows.shape.at(1));
  image.width = static_cast<int>(rows.shape.at(2));
  image.channels = static_cast<int>(rows.shape.at(3));
  image.pixels = rows.u8;
  return image;
}

// A camera's stored stream: obs/<camera>_image (Robomimic), LIBERO's obs/agentview_rgb and
// obs/eye_in_hand_rgb.
std::string stored_key(bool libero, const std::string& camera) {
  if (!libero) return camera + "_image";
  return (camera == "robot0_eye_in_hand" ? "eye_in_hand" : camera) + "_rgb";
}

// The stored frames of each camera, upright (LiberoReader flips a file stored upside down).
int play_stored(const ds::DatasetReader& reader, const std::string& name, const PlaybackOptions& o,
                const WriteFrame& write) {
  const bool libero = ds::detect_layout(reader) == ds::Layout::Libero;
  std::unique_ptr<ds::LiberoReader> libero_reader;
  if (libero) libero_reader = std::make_unique<ds::LiberoReader>(o.data);
  std::vector<std::string> keys;
  const auto info = reader.demo_info(name);
  for (const auto& camera : o.cameras) {
    keys.push_back(stored_key(libero, camera));
    const auto it = info.datasets.find("obs/" + keys.back());
    if (it == info.datasets.end() || it->second.size() != 4 || info.dtypes.at(it->first) != "uint8")
      throw std::invalid_argument(fmt::format("{} {}: no stored frames obs/{} (give --camera of a stored stream, or --frames states)",
                                              reader.path(), name, keys.back()));
  }
  for (std::size_t t = 0; t < info.num_samples; ++t) {
    std::vector<Image> images;
    for (const auto& key : keys)
      images.push_back(to_image(libero ? libero_reader->read_frames(name, key, t, t + 1) : reader.read_rows(name, "obs/" + key, t, t + 1)));
    write(qwm::envs::side_by_side(images));
  }
  return static_cast<int>(info.num_samples);
}

void run_playback(PlaybackOptions o) {
  if (o.cameras.empty()) o.cameras = {"agentview"};
  ds::DatasetReader reader(o.data);
  if (reader.demo_names().empty()) throw std::invalid_argument(o.data + ": the file has no demos");
  const auto name = demo_name(reader, o.demo);
  std::unique_ptr<qwm::envs::VideoWriter> video;  // opened at the first frame, which sets its size
  const WriteFrame write = [&](const Image& frame) {
    if (!video) video = std::make_unique<qwm::envs::VideoWriter>(o.out, frame.width, frame.height, o.fps);
    video->write(frame);
  };
  const int frames = o.frames == "stored" ? play_stored(reader, name, o, write) : play_states(reader, name, o, write);
  if (!video) throw std::invalid_argument(fmt::format("{} {}: the demo has no frames", o.data, name));
  video->close();
  std::cout << fmt::format("wrote {} ({} frames of {} {} from its {}, {}, cameras {})\n", o.out, frames, o.data, name,
                           o.frames == "stored" ? "stored frames" : "states", video->codec(), fmt::join(o.cameras, ","));
}

qwm::cli::Command playback_command(
    "playback", "a demo of a robomimic or LIBERO file as a video (MP4): its states re-rendered, or its stored frames",
    [](CLI::App& cmd) {
      auto o = std::make_shared<PlaybackOptions>();
      cmd.add_option("--data", o->data, "HDF5 demo file (robomimic or LIBERO layout)")->required();
      cmd.add_option("--demo", o->demo, "demo name (demo_7) or index (7)")->required();
      cmd.add_option("--out", o->out, "output MP4")->required();
      cmd.add_option("--camera", o->cameras, "camera; repeat for several side by side (default agentview)");
      cmd.add_option("--frames", o->frames, "states: re-render the MuJoCo states; stored: the file's own camera frames")
          ->capture_default_str()
          ->check(CLI::IsMember({"states", "stored"}));
      cmd.add_option("--size", o->size, "rendered frame side in pixels (states)")->capture_default_str()->check(CLI::Range(16, 2048));
      cmd.add_option("--fps", o->fps, "frames per second")->capture_default_str()->check(CLI::Range(1.0, 240.0));
      cmd.add_option("--task", o->task, "the task the file was recorded on (default: from its env_args), for a demo without a usable model_file");
      cmd.callback([o] { run_playback(*o); });
    });

}  // namespace
