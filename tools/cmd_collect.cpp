// `qwm collect`: runs a scripted expert for N seeded episodes and writes the demonstrations as a
// Robomimic-layout HDF5 file (docs/datasets.md), optionally with camera images and MP4 videos. A
// pixel task (libero_<i>) writes LIBERO's layout with both of its cameras.
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "envs/dataset/hdf5_dataset.h"
#include "envs/dataset/libero_dataset.h"
#include "envs/env.h"
#include "envs/pixel_tasks.h"
#include "envs/experts/expert.h"
#include "envs/render/video_writer.h"
#include "qwm/progress_printer.h"
#include "tools/command_registry.h"

namespace {

using qwm::envs::dataset::Array;
using qwm::envs::dataset::DatasetWriter;
using qwm::envs::dataset::Demo;
using qwm::envs::dataset::LiberoDemo;
using qwm::envs::dataset::LiberoWriter;

struct CollectOptions {
  std::string task, quality = "ph", out, video_dir;
  int episodes = 0, horizon = 0, size = 128;
  uint64_t seed = 0;
  std::vector<std::string> cameras;
  bool all = false;
  double valid_fraction = 0.1;
  int gzip = 4;
};

nlohmann::json make_env_args(const CollectOptions& o, int horizon) {
  const bool images = !o.cameras.empty();
  nlohmann::json controller = {
      {"type", "OSC_POSE"},        {"input_max", 1},
      {"input_min", -1},           {"output_max", {0.05, 0.05, 0.05, 0.5, 0.5, 0.5}},
      {"output_min", {-0.05, -0.05, -0.05, -0.5, -0.5, -0.5}},
      {"kp", 150},                 {"damping", 1},
      {"impedance_mode", "fixed"}, {"control_delta", true},
      {"uncouple_pos_ori", true},  {"interpolation", nullptr}};
  return {{"env_name", qwm::envs::robosuite_name(o.task)},
          {"type", 1},  // robomimic EnvType.ROBOSUITE_TYPE
          {"env_type", "qwm_mujoco"},
          {"qwm", {{"task", o.task}, {"quality", o.quality}, {"seed", o.seed},
                   {"episodes", o.episodes}, {"generator", "qwm collect"}}},
          {"env_kwargs",
           {{"robots", {"Panda"}}, {"control_freq", 20}, {"horizon", horizon},
            {"has_renderer", false}, {"has_offscreen_renderer", images},
            {"use_camera_obs", images}, {"use_object_obs", true}, {"ignore_done", true},
            {"reward_shaping", false}, {"camera_names", o.cameras},
            {"camera_heights", o.size}, {"camera_widths", o.size}, {"camera_depths", false},
            {"controller_configs", controller}}}};
}

// Per-episode buffers, turned into a Demo at the end.
struct EpisodeRecorder {
  std::vector<double> states, actions, rewards;
  std::vector<int64_t> dones;
  std::map<std::string, std::vector<double>> low_dim, next_low_dim;
  std::map<std::string, std::vector<uint8_t>> images, next_images;
  std::map<std::string, std::vector<size_t>> image_shape;  // H, W, C
  size_t steps = 0, state_size = 0;

  static void add_obs(const qwm::envs::Observation& obs,
                      std::map<std::string, std::vector<double>>& low,
                      std::map<std::string, std::vector<uint8_t>>& pixels,
                      std::map<std::string, std::vector<size_t>>& shapes) {
    for (const auto& [key, values] : obs.low_dim) {
      low[key].insert(low[key].end(), values.begin(), values.end());
    }
    for (const auto& [key, image] : obs.images) {
      pixels[key].insert(pixels[key].end(), image.pixels.begin(), image.pixels.end());
      shapes[key] = {size_t(image.height), size_t(image.width), size_t(image.channels)};
    }
  }

  void record(const std::vector<double>& state, const qwm::envs::Observation& obs,
              const std::vector<double>& action, const qwm::envs::StepResult& result) {
    state_size = state.size();
    states.insert(states.end(), state.begin(), state.end());
    actions.insert(actions.end(), action.begin(), action.end());
    rewards.push_back(result.reward);
    dones.push_back(result.success || result.terminated || result.truncated ? 1 : 0);
    add_obs(obs, low_dim, images, image_shape);
    add_obs(result.obs, next_low_dim, next_images, image_shape);
    ++steps;
  }

  Demo to_demo(const std::string& model_xml) {
    Demo demo;
    const size_t n = steps;
    demo.model_file = model_xml;
    demo.states = Array::float64({n, state_size}, std::move(states));
    const size_t action_dim = actions.size() / std::max<size_t>(n, 1);  // before the move below
    demo.actions = Array::float64({n, action_dim}, std::move(actions));
    demo.rewards = std::move(rewards);
    demo.dones = std::move(dones);
    if (!demo.dones.empty()) demo.dones.back() = 1;  // Robomimic: 1 at the last step
    auto low_dim_arrays = [n](std::map<std::string, std::vector<double>>& in,
                              std::map<std::string, Array>& out) {
      for (auto& [key, values] : in) {
        const size_t width = values.size() / n;
        out[key] = Array::float64({n, width}, std::move(values));
      }
    };
    auto image_arrays = [&](std::map<std::string, std::vector<uint8_t>>& in,
                            std::map<std::string, Array>& out) {
      for (auto& [key, pixels] : in) {
        const auto& s = image_shape.at(key);
        out[key] = Array::uint8({n, s[0], s[1], s[2]}, std::move(pixels));
      }
    };
    low_dim_arrays(low_dim, demo.obs);
    low_dim_arrays(next_low_dim, demo.next_obs);
    image_arrays(images, demo.obs);
    image_arrays(next_images, demo.next_obs);
    return demo;
  }
};

// LIBERO keeps no next_obs (the next observation is the next row) and marks only the last step done.
LiberoDemo to_libero_demo(Demo demo) {
  LiberoDemo out;
  out.model_file = std::move(demo.model_file);
  out.states = std::move(demo.states);
  out.actions = std::move(demo.actions);
  out.rewards = std::move(demo.rewards);
  out.dones.assign(demo.dones.size(), 0);
  if (!out.dones.empty()) out.dones.back() = 1;
  out.obs = std::move(demo.obs);
  return out;
}

qwm::envs::dataset::LiberoMeta libero_meta(const std::string& task) {
  const auto& info = qwm::envs::pixel_task_info(task);
  qwm::envs::dataset::LiberoMeta meta;
  meta.env_name = info.env_name();
  meta.problem_info = {info.problem_name, "robosuite", info.instruction};
  meta.bddl_file_name = info.bddl_file_name();
  meta.bddl_file_content = info.bddl_content();
  return meta;
}

void print_progress(qwm::ProgressPrinter& printer, int done, int total, int kept, double seconds) {
  const int width = 30;
  const int filled = total > 0 ? width * done / total : width;
  printer.print(fmt::format("[{}{}] {}/{} episodes, {} demos kept, {:.1f} s", std::string(filled, '#'),
                            std::string(width - filled, '.'), done, total, kept, seconds),
                done == total);
}

void run_collect(const CollectOptions& o) {
  if (o.episodes <= 0) throw std::invalid_argument("--episodes must be positive");
  if (o.out.empty()) throw std::invalid_argument("--out is required");
  const auto qualities = qwm::envs::expert_qualities();
  if (std::find(qualities.begin(), qualities.end(), o.quality) == qualities.end()) {
    throw std::invalid_argument("unknown --quality '" + o.quality + "'; use ph or mh");
  }
  if (!o.video_dir.empty()) std::filesystem::create_directories(o.video_dir);

  const bool libero = qwm::envs::is_pixel_task(o.task);
  if (libero && !o.cameras.empty()) {
    throw std::invalid_argument("--images: a pixel task always records its two cameras (agentview_rgb, eye_in_hand_rgb)");
  }
  if (libero && o.gzip == 0) throw std::invalid_argument("--gzip 0: LIBERO files compress their images (use 1..9)");
  qwm::envs::EnvOptions env_options;
  env_options.horizon = o.horizon;
  env_options.cameras = libero ? qwm::envs::pixel_task_cameras() : o.cameras;
  env_options.image_width = o.size;
  env_options.image_height = o.size;
  auto env = qwm::envs::make_env(o.task, env_options);
  qwm::envs::dataset::WriteOptions write_options;
  write_options.image_gzip_level = o.gzip;
  std::unique_ptr<DatasetWriter> robomimic_writer;
  std::unique_ptr<LiberoWriter> libero_writer;
  if (libero) {
    libero_writer = std::make_unique<LiberoWriter>(o.out, libero_meta(o.task), write_options);
  } else {
    robomimic_writer = std::make_unique<DatasetWriter>(o.out, make_env_args(o, env->horizon()).dump(4), write_options);
  }
  auto demos_written = [&] { return libero ? libero_writer->demos_written() : robomimic_writer->demos_written(); };

  std::map<std::string, std::vector<std::string>> tag_demos;
  std::vector<std::string> successful, failed;
  const auto start = std::chrono::steady_clock::now();
  qwm::ProgressPrinter progress;
  int unstable = 0;
  for (int episode = 0; episode < o.episodes; ++episode) {
    const uint64_t episode_seed = o.seed + static_cast<uint64_t>(episode);
    auto expert = qwm::envs::make_expert(o.task, o.quality, episode_seed);
    EpisodeRecorder recorder;
    std::unique_ptr<qwm::envs::VideoWriter> video;
    auto video_frame = [&](const qwm::envs::Observation& obs) -> qwm::envs::Image {
      if (!obs.images.empty()) return obs.images.front().second;
      return env->render("agentview", o.size, o.size);
    };
    qwm::envs::Observation obs = env->reset(episode_seed);
    if (!o.video_dir.empty()) {
      video = std::make_unique<qwm::envs::VideoWriter>(
          fmt::format("{}/episode_{}.mp4", o.video_dir, episode), o.size, o.size, 20.0);
      video->write(video_frame(obs));
    }
    bool success = false, is_unstable = false;
    for (;;) {
      const std::vector<double> state = env->get_state();
      const std::vector<double> action = expert->act(obs, *env);
      qwm::envs::StepResult result = env->step(action);
      if (video) video->write(video_frame(result.obs));
      recorder.record(state, obs, action, result);
      success = success || result.success;
      is_unstable = result.unstable;
      obs = std::move(result.obs);
      if (result.terminated || result.truncated || result.unstable) break;
    }
    unstable += is_unstable ? 1 : 0;
    if ((success || o.all) && !is_unstable && recorder.steps > 0) {
      Demo demo = recorder.to_demo(env->model_xml());
      if (o.all) demo.int_attrs["success"] = success ? 1 : 0;
      const std::string name = libero ? libero_writer->write_demo(to_libero_demo(std::move(demo)))
                                      : robomimic_writer->write_demo(demo);
      (success ? successful : failed).push_back(name);
      tag_demos[expert->tag()].push_back(name);
    }
    print_progress(progress, episode + 1, o.episodes,
                   static_cast<int>(demos_written()),
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  progress.finish();
  if (libero) {
    const size_t written = libero_writer->demos_written(), samples = libero_writer->total_samples();
    libero_writer->commit();
    std::cout << fmt::format("wrote {} (LIBERO layout): {} demos ({} successful of {} episodes, {} unstable), "
                             "{} samples, {}x{} images{}\n",
                             o.out, written, successful.size(), o.episodes, unstable, samples, o.size, o.size,
                             written == qwm::envs::dataset::kLiberoDemosPerTask ? "" : "; LIBERO expects 50 demos");
    return;
  }
  DatasetWriter& writer = *robomimic_writer;

  // Filter keys: train/valid and 20_percent for every file; 10_demos (the paper's Lift setting);
  // worse/okay/better (+ _train/_valid) for mh; successful/failed with --all.
  const auto& names = writer.demo_names();
  auto keys = qwm::envs::dataset::standard_filter_keys(names, o.valid_fraction, o.seed);
  if (names.size() >= 10) {
    auto subset = keys.at("train");
    subset.insert(subset.end(), keys.at("valid").begin(), keys.at("valid").end());
    std::mt19937_64 rng(o.seed + 10);
    std::shuffle(subset.begin(), subset.end(), rng);
    subset.resize(10);
    std::sort(subset.begin(), subset.end(), [](const std::string& a, const std::string& b) {
      return std::stoi(a.substr(5)) < std::stoi(b.substr(5));
    });
    keys["10_demos"] = subset;
  }
  if (o.quality == "mh") {
    const std::set<std::string> train(keys.at("train").begin(), keys.at("train").end());
    for (const std::string tag : {"worse", "okay", "better"}) {
      const auto& demos = tag_demos[tag];
      keys[tag] = demos;
      for (const auto& name : demos) keys[tag + (train.count(name) ? "_train" : "_valid")].push_back(name);
      keys.try_emplace(tag + "_train");
      keys.try_emplace(tag + "_valid");
    }
  }
  if (o.all) {
    keys["successful"] = successful;
    keys["failed"] = failed;
  }
  for (const auto& [key, demos] : keys) writer.write_filter_key(key, demos);
  const size_t written = writer.demos_written(), samples = writer.total_samples();
  writer.commit();
  std::cout << fmt::format("wrote {}: {} demos ({} successful of {} episodes, {} unstable), {} samples; "
                           "filter keys: {}\n",
                           o.out, written, successful.size(), o.episodes, unstable, samples,
                           fmt::join([&] {
                             std::vector<std::string> k;
                             for (const auto& [key, demos] : keys) k.push_back(key);
                             return k;
                           }(), ", "));
  if (written == 0) {
    std::cout << "note: no successful episode; rerun with more --episodes or --all to keep failures\n";
  }
}

qwm::cli::Command collect_command(
    "collect", "record scripted-expert demonstrations into a Robomimic- or LIBERO-layout HDF5 file",
    [](CLI::App& cmd) {
      auto o = std::make_shared<CollectOptions>();
      cmd.add_option("--task", o->task,
                     fmt::format("{} (a pixel task writes LIBERO's layout)", fmt::join(qwm::envs::expert_tasks(), " | ")))
          ->required();
      cmd.add_option("--quality", o->quality, "ph (proficient) | mh (mixed skill, tagged worse/okay/better)")
          ->capture_default_str();
      cmd.add_option("--episodes", o->episodes, "episodes to run (seeds seed .. seed+N-1)")
          ->required()
          ->check(CLI::PositiveNumber);
      cmd.add_option("--out", o->out, "output .hdf5 (written as <out>.partial, renamed when complete)")
          ->required();
      cmd.add_option("--seed", o->seed, "first episode seed")->capture_default_str();
      cmd.add_option("--images", o->cameras, "cameras to record as obs/<camera>_image (agentview,robot0_eye_in_hand)")
          ->delimiter(',');
      cmd.add_option("--size", o->size, "image width = height in pixels")
          ->capture_default_str()
          ->check(CLI::Range(8, 1024));
      cmd.add_option("--video", o->video_dir, "also write one MP4 per episode into this folder");
      cmd.add_flag("--all", o->all, "keep failed episodes too (demo attribute success = 0/1)");
      cmd.add_option("--horizon", o->horizon, "episode horizon (default: the task's)")->check(CLI::NonNegativeNumber);
      cmd.add_option("--valid-fraction", o->valid_fraction, "share of demos in the 'valid' filter key")
          ->capture_default_str()
          ->check(CLI::Range(0.0, 0.9));
      cmd.add_option("--gzip", o->gzip, "gzip level of image datasets (0 = none)")
          ->capture_default_str()
          ->check(CLI::Range(0, 9));
      cmd.callback([o] { run_collect(*o); });
    });

}  // namespace
