// qwm bench pixel: the speed of learning from pixels at 64 and 128 px (docs/performance.md, "From
// pixels" and "Pixel networks: channels-last and bfloat16"): offscreen rendering of a pixel task's
// two cameras, then per compute variant (compute.dtype x compute.channels_last, timed in turns in
// one invocation) the encoder's forward rows/s, pixel agent updates/s (the pixel cpu profile's
// agent, batch and UTD), the video world model's training steps/s (autoencoder and denoiser) and
// predictions/s, and env steps/s of a short pixel EXPO run with training included (the profile,
// updates from the first step on).
#ifdef QWM_BUILD_BENCH
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "envs/env.h"
#include "envs/tasks/libero_language.h"
#include "models/video_world_model.h"
#include "qwm/pixel_agent.h"
#include "qwm/pixel_trainer.h"
#include "qwm/run_config.h"
#include "tools/bench_dtypes.h"
#include "tools/command_registry.h"

namespace {

struct BenchPixelOptions {
  bool json = false;
  std::vector<int> sizes{64, 128};
  double seconds = 3.0;    // per encoder / update / world-model measurement and variant
  int64_t env_steps = 200;  // of the training measurement
  int rounds = 1;          // each variant measured `rounds` times, in turns; the median is reported
  bool world_model = true;  // also time the video world model
  std::vector<std::string> dtypes{"float32", "bfloat16"};          // compute.dtype
  std::vector<std::string> layouts{"channels_last", "contiguous"};  // compute.channels_last true / false
  std::vector<std::string> configs{"configs/expo-pixel/libero_28.yaml", "configs/profiles/pixel-cpu.yaml"};
};

// One compute variant: its name and the config overrides that select it.
struct Variant {
  std::string dtype, layout;
  std::string name() const { return dtype + "/" + layout; }
  std::vector<std::string> overrides() const {
    return {"compute.dtype=" + dtype, std::string("compute.channels_last=") + (layout == "channels_last" ? "true" : "false")};
  }
};

std::vector<Variant> variants(const BenchPixelOptions& o) {
  std::vector<Variant> out;
  for (const auto& dtype : o.dtypes) {
    qwm::bench::parse_compute_dtype("pixel", dtype);
    for (const auto& layout : o.layouts) {
      if (layout != "channels_last" && layout != "contiguous")
        throw std::invalid_argument(fmt::format("bench pixel: --layouts has '{}': use channels_last or contiguous", layout));
      out.push_back({dtype, layout});
    }
  }
  if (out.empty()) throw std::invalid_argument("bench pixel: no variant to time (--dtypes, --layouts)");
  return out;
}

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Repeats `work` (which returns how many items it did) for about `seconds`; items per second.
template <class Work>
double rate(double seconds, Work work) {
  work();  // warm-up: allocations, GL state, oneDNN's kernels
  const auto start = std::chrono::steady_clock::now();
  double items = 0;
  do items += work(); while (seconds_since(start) < seconds);
  return items / seconds_since(start);
}

// The 1, 5 and 15 minute load averages (/proc/loadavg), to print beside the rates.
std::vector<double> load_average() {
  std::ifstream file("/proc/loadavg");
  std::vector<double> load(3, 0.0);
  for (auto& value : load) file >> value;
  return load;
}

double median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  const size_t n = values.size();
  return n % 2 ? values[n / 2] : 0.5 * (values[n / 2 - 1] + values[n / 2]);
}

// What one variant holds between its rounds: the agent and a world model with their optimisers.
struct VariantState {
  Variant variant;
  qwm::RunConfig config;
  std::unique_ptr<qwm::PixelAgent> agent;
  qwm::models::VideoWorldModel world_model{nullptr};
  std::unique_ptr<torch::optim::Adam> autoencoder_adam, dynamics_adam;
  std::map<std::string, std::vector<double>> rates;  // per measurement, one per round
};

// The video world model of the profile (video_world_model.model) for this task's sizes.
qwm::models::VideoWorldModel make_world_model(const qwm::RunConfig& config, int64_t proprio_dim, int64_t action_dim) {
  auto options = config.video_world_model.training.model;  // compute comes with it (load_run_config)
  options.cameras = config.pixel.cameras;
  options.autoencoder.image_size = config.pixel.image_size;
  options.proprio_dim = proprio_dim;
  options.action_dim = action_dim;
  options.vocab_size =
      config.pixel.instruction ? static_cast<int64_t>(qwm::envs::tasks::instruction_vocabulary().size()) + 1 : 0;
  return qwm::models::VideoWorldModel(options);
}

// The world model's rates on rows of the replay: autoencoder steps/s (reconstruction of camera 0,
// backward, Adam), denoiser steps/s (flow-matching loss, backward, Adam) and predictions/s (one
// sampled next state per row, decoded to both cameras' frames, as the search asks for).
void time_world_model(const BenchPixelOptions& o, VariantState& s, const qwm::PixelBatch& rows) {
  auto& model = s.world_model;
  const int64_t batch = s.config.video_world_model.training.batch;
  const auto frames = rows.obs.images.front().narrow(0, 0, batch);
  s.rates["autoencoder_steps_per_s"].push_back(rate(o.seconds, [&] {
    s.autoencoder_adam->zero_grad();
    model->autoencoder(0)->reconstruction_loss(frames).backward();
    s.autoencoder_adam->step();
    return 1.0;
  }));
  qwm::models::VideoState state, next;
  {
    torch::NoGradGuard no_grad;
    state = model->encode(rows.obs);
    next = model->encode(rows.next_obs);
  }
  auto slice = [batch](const qwm::models::VideoState& v) {
    return qwm::models::VideoState{v.latents.narrow(0, 0, batch), v.proprio.narrow(0, 0, batch), v.tokens.defined() ? v.tokens.narrow(0, 0, batch) : v.tokens};
  };
  const auto actions = rows.actions.narrow(0, 0, batch);
  s.rates["world_model_steps_per_s"].push_back(rate(o.seconds, [&] {
    s.dynamics_adam->zero_grad();
    model->loss(slice(state), actions, slice(next), s.agent->generator()).total.backward();
    s.dynamics_adam->step();
    return 1.0;
  }));
  const int64_t predictions = 16;
  s.rates["world_model_predictions_per_s"].push_back(rate(o.seconds, [&] {
    c10::InferenceMode guard;
    const auto sampled = model->sample_next(
        qwm::models::VideoState{state.latents.narrow(0, 0, predictions), state.proprio.narrow(0, 0, predictions),
                                state.tokens.defined() ? state.tokens.narrow(0, 0, predictions) : state.tokens},
        rows.actions.narrow(0, 0, predictions), 1, s.agent->generator());
    model->decode(sampled.latents);
    return static_cast<double>(predictions);
  }));
}

// env steps/s of a short run of the profile in this variant, learning from the first step.
double time_training(const BenchPixelOptions& o, const Variant& variant, int size, int round) {
  const auto runs = std::filesystem::temp_directory_path() / fmt::format("qwm-bench-pixel-{}", ::getpid());
  auto overrides = variant.overrides();
  for (const auto& item : {fmt::format("pixel.image_size={}", size), fmt::format("train.env_steps={}", o.env_steps),
                           std::string("train.start_steps=1"), std::string("train.eval_every=0"),
                           std::string("train.eval_episodes=1"), std::string("train.progress=false"),
                           std::string("train.checkpoint_every=0"), fmt::format("train.horizon={}", o.env_steps),
                           "runs_dir=" + runs.string(), fmt::format("name=s{}-r{}", size, round)})
    overrides.push_back(item);
  auto run_config = qwm::load_run_config(o.configs, overrides);
  run_config.replay.offline_data.clear();  // online only: the speed does not depend on the demos
  // The final evaluation episode and checkpoint are outside the steps: time the loop by metrics.
  run_config.train.log_every = o.env_steps;
  const auto summary = qwm::train_pixel(run_config);
  double loop_seconds = 0;
  for (const auto& row : qwm::read_metrics(summary.run_dir))
    if (row.metric == "wall_seconds") loop_seconds = row.value;
  std::filesystem::remove_all(runs);
  return static_cast<double>(o.env_steps) / loop_seconds;
}

nlohmann::json bench_size(const BenchPixelOptions& o, int size) {
  const std::string size_override = fmt::format("pixel.image_size={}", size);
  qwm::RunConfig config = qwm::load_run_config(o.configs, {size_override});
  auto env = qwm::make_pixel_env(config);
  env->reset(0);
  nlohmann::json out;
  out["render_fps"] = rate(o.seconds, [&] {  // frames: one observation renders both cameras
    env->observe();
    return 2.0;
  });
  const auto obs = qwm::pixel_observation(env->observe(), config.pixel);
  const int64_t proprio_dim = obs.proprio.size(1), action_dim = env->action_dim();

  // A replay with a few hundred real frames; updates and encoder rows draw from it.
  qwm::PixelReplayBuffer replay(qwm::pixel_replay_spec(config.pixel, proprio_dim, action_dim), 1000, 0.0);
  replay.begin_episode(0, obs);
  for (int t = 0; t < 300; ++t) {
    auto step = env->step(std::vector<double>(static_cast<size_t>(action_dim), 0.0));
    replay.add_step(0, torch::zeros({action_dim}), 0.0, false, qwm::pixel_observation(step.obs, config.pixel));
    if (step.truncated) replay.begin_episode(0, qwm::pixel_observation(env->reset(t), config.pixel));
  }

  std::vector<VariantState> states;
  for (const auto& variant : variants(o)) {
    VariantState s;
    s.variant = variant;
    auto overrides = variant.overrides();
    overrides.push_back(size_override);
    s.config = qwm::load_run_config(o.configs, overrides);
    s.agent = std::make_unique<qwm::PixelAgent>(s.config, proprio_dim, action_dim);
    if (o.world_model) {
      torch::manual_seed(0);
      s.world_model = make_world_model(s.config, proprio_dim, action_dim);
      const auto& training = s.config.video_world_model.training;
      s.autoencoder_adam = std::make_unique<torch::optim::Adam>(s.world_model->autoencoder_parameters(),
                                                                torch::optim::AdamOptions(training.autoencoder_lr));
      s.dynamics_adam = std::make_unique<torch::optim::Adam>(s.world_model->dynamics_parameters(),
                                                             torch::optim::AdamOptions(training.lr));
    }
    states.push_back(std::move(s));
  }
  const int64_t utd = config.train.utd, batch = config.train.batch;
  for (int round = 0; round < o.rounds; ++round) {
    for (auto& s : states) {  // the variants take turns, so that a change of load hits all of them
      auto& agent = *s.agent;
      const auto rows = replay.sample(256, 1, agent.generator());
      s.rates["encoder_rows_per_s"].push_back(rate(o.seconds, [&] {
        c10::InferenceMode guard;
        agent.encoder()->eval();
        agent.encoder()->forward(rows.obs);
        return 256.0;
      }));
      s.rates["pixel_updates_per_s"].push_back(rate(o.seconds, [&] {
        agent.update(replay.sample(batch, utd, agent.generator()), utd);
        return static_cast<double>(utd);
      }));
      if (o.world_model) time_world_model(o, s, rows);
      if (o.env_steps > 0) s.rates["env_steps_per_s"].push_back(time_training(o, s.variant, size, round));
    }
  }
  for (const auto& s : states) {
    nlohmann::json v{{"dtype", s.variant.dtype}, {"layout", s.variant.layout}};
    for (const auto& [name, values] : s.rates) {
      v[name] = median(values);
      v[name + "_rounds"] = values;
      v[name + "_vs_first"] = median(values) / median(states.front().rates.at(name));
    }
    out["variants"].push_back(v);
  }
  out["utd"] = utd;
  out["batch"] = batch;
  out["world_model_batch"] = config.video_world_model.training.batch;
  out["world_model_width"] = config.video_world_model.training.model.width;
  return out;
}

std::string rate_text(const nlohmann::json& v, const std::string& name, const char* format) {
  if (!v.contains(name)) return "-";
  return fmt::format(fmt::runtime(format), v[name].get<double>()) + fmt::format(" ({:.2f}x)", v[name + "_vs_first"].get<double>());
}

void run_bench_pixel(const BenchPixelOptions& o) {
  variants(o);  // a bad --dtypes / --layouts fails before anything renders
  nlohmann::json result;
  result["task"] = qwm::load_run_config(o.configs, {}).task;
  result["threads"] = torch::get_num_threads();
  result["rounds"] = o.rounds;
  result["load_average_start"] = load_average();
  for (int size : o.sizes) result["by_size"][std::to_string(size)] = bench_size(o, size);
  result["load_average_end"] = load_average();
  if (o.json) {
    std::cout << result.dump(2) << "\n";
    return;
  }
  const auto& start = result["load_average_start"];
  const auto& end = result["load_average_end"];
  std::cout << fmt::format("bench pixel: {}, {} LibTorch threads, pixel cpu profile, load {:.2f} -> {:.2f}; "
                           "medians of {} round(s), (x) against the first variant\n",
                           result["task"].get<std::string>(), torch::get_num_threads(), start[0].get<double>(),
                           end[0].get<double>(), o.rounds);
  for (const auto& [size, r] : result["by_size"].items()) {
    std::cout << fmt::format("  {:>3} px: render {:.0f} frames/s; batch {}, utd {}; world model width {}, batch {}\n", size,
                             r["render_fps"].get<double>(), r["batch"].get<int64_t>(), r["utd"].get<int64_t>(),
                             r["world_model_width"].get<int64_t>(), r["world_model_batch"].get<int64_t>());
    for (const auto& v : r["variants"])
      std::cout << fmt::format(
          "    {:<24} encoder {} rows/s | updates {}/s | training {} env steps/s | autoencoder {} steps/s | "
          "world model {} steps/s, {} predictions/s\n",
          v["dtype"].get<std::string>() + " " + v["layout"].get<std::string>(), rate_text(v, "encoder_rows_per_s", "{:.0f}"),
          rate_text(v, "pixel_updates_per_s", "{:.1f}"), rate_text(v, "env_steps_per_s", "{:.1f}"),
          rate_text(v, "autoencoder_steps_per_s", "{:.1f}"), rate_text(v, "world_model_steps_per_s", "{:.1f}"),
          rate_text(v, "world_model_predictions_per_s", "{:.0f}"));
  }
}

qwm::cli::Command bench_pixel_command(
    "bench pixel",
    "time rendering, the pixel encoder, pixel agent updates, the video world model and pixel EXPO training at 64 and "
    "128 px, per compute dtype and layout",
    [](CLI::App& cmd) {
      auto o = std::make_shared<BenchPixelOptions>();
      cmd.add_option("--sizes", o->sizes, "image sizes")->delimiter(',')->capture_default_str();
      cmd.add_option("--seconds", o->seconds, "seconds per measurement and variant")
          ->capture_default_str()
          ->check(CLI::Range(0.05, 600.0));
      cmd.add_option("--env-steps", o->env_steps, "env steps of the training measurement (0: none)")
          ->capture_default_str()
          ->check(CLI::Range(0, 100000));
      cmd.add_option("--rounds", o->rounds, "rounds of every measurement, the variants in turns; medians reported")
          ->capture_default_str()
          ->check(CLI::Range(1, 100));
      qwm::bench::add_dtypes_option(cmd, o->dtypes, "compute.dtype values timed in turns");
      cmd.add_option("--layouts", o->layouts,
                     "compute.channels_last values timed in turns (channels_last, contiguous); with --dtypes the "
                     "first variant is the ratios' reference")
          ->delimiter(',')
          ->capture_default_str();
      cmd.add_flag("--no-world-model", [o](int64_t) { o->world_model = false; }, "skip the video world model");
      cmd.add_option("--config", o->configs, "the run configs (default: expo-pixel libero_28 + pixel-cpu)");
      cmd.add_flag("--json", o->json, "print one JSON object");
      cmd.callback([o] { run_bench_pixel(*o); });
    });

}  // namespace
#endif  // QWM_BUILD_BENCH
