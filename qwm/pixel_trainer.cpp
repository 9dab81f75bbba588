#include "qwm/pixel_trainer.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>

#include "envs/dataset/libero_dataset.h"
#include "envs/pixel_tasks.h"
#include "envs/tasks/libero_language.h"
#include "qwm/pixel_agent.h"
#include "qwm/pixel_search_policy.h"
#include "qwm/runtime.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

torch::Tensor image_tensor(const envs::Image& image) {
  return torch::from_blob(const_cast<uint8_t*>(image.pixels.data()), {1, image.height, image.width, image.channels},
                          torch::kUInt8)
      .clone();
}

std::vector<double> action_values(const torch::Tensor& row) {
  const auto c = row.detach().to(torch::kCPU, torch::kFloat64).contiguous();
  return std::vector<double>(c.data_ptr<double>(), c.data_ptr<double>() + c.numel());
}

// train.eval_video: every agentview frame of evaluation episode 0, from its first observation to
// its last (docs/training.md "TensorBoard").
class FirstEpisodeFrames {
 public:
  void observe(const ObservedStep& step) {
    if (step.episode != 0) return;
    frames_.push_back(step.obs.image(kCamera));
    if (step.done) frames_.push_back(step.result.obs.image(kCamera));
  }
  const std::vector<envs::Image>& frames() const { return frames_; }

 private:
  static constexpr const char* kCamera = "agentview_rgb";
  std::vector<envs::Image> frames_;
};

// Seeded evaluation episodes with the Eval mode, the agent's generator re-seeded as in evaluate();
// `first_episode` (may be null) sees the steps of episode 0.
EvalResult evaluate_pixel(PixelSearchPolicy& policy, const RunConfig& config, const EvalOptions& options,
                          FirstEpisodeFrames* first_episode) {
  auto& generator = policy.agent().generator();
  const auto saved = generator.get_state();
  generator.set_current_seed(options.seed);
  EvalResult result;
  std::map<int, FrameHistory> histories;  // per evaluation episode
  try {
    result = run_observed_episodes(
        [&config] { return make_pixel_env(config); }, options,
        [&](const std::vector<const envs::Observation*>& obs, const std::vector<int>& episodes) {
          std::vector<models::PixelObservation> rows;
          for (size_t i = 0; i < obs.size(); ++i) {
            const auto frame = pixel_observation(*obs[i], config.pixel);
            auto [history, first] = histories.try_emplace(episodes[i], config.pixel.frame_stack);
            rows.push_back(first ? history->second.start(frame) : history->second.push(frame));
          }
          return policy.act(stack_pixel_observations(rows), ActMode::Eval);
        },
        [first_episode](const ObservedStep& step) {
          if (first_episode) first_episode->observe(step);
        });
  } catch (...) {
    generator.set_state(saved);
    throw;
  }
  generator.set_state(saved);
  return result;
}

}  // namespace

models::PixelObservation pixel_observation(const envs::Observation& obs, const PixelConfig& pixel) {
  models::PixelObservation out;
  for (const auto& key : pixel.cameras) {
    const auto& image = obs.image(key);
    if (image.height != pixel.image_size || image.width != pixel.image_size || image.channels != 3) {
      throw std::invalid_argument(fmt::format("image '{}' is {} x {} x {} but pixel.image_size is {}", key, image.height,
                                              image.width, image.channels, pixel.image_size));
    }
    out.images.push_back(image_tensor(image));
  }
  std::vector<float> proprio;
  for (const auto& key : pixel.proprio_keys)
    for (double v : obs.at(key)) proprio.push_back(static_cast<float>(v));
  out.proprio = torch::tensor(proprio, torch::kFloat32).reshape({1, static_cast<int64_t>(proprio.size())});
  if (pixel.instruction) {
    if (obs.instruction_tokens.empty())
      throw std::invalid_argument("pixel.instruction = true but the observation has no instruction (a state task?)");
    out.tokens = torch::tensor(obs.instruction_tokens, torch::kLong).unsqueeze(0);
  }
  return out;
}

models::PixelObservation stack_pixel_observations(const std::vector<models::PixelObservation>& rows) {
  models::PixelObservation out;
  for (size_t c = 0; c < rows.at(0).images.size(); ++c) {
    std::vector<torch::Tensor> parts;
    for (const auto& row : rows) parts.push_back(row.images[c]);
    out.images.push_back(torch::cat(parts));
  }
  std::vector<torch::Tensor> proprio, tokens;
  for (const auto& row : rows) {
    proprio.push_back(row.proprio);
    if (row.tokens.defined()) tokens.push_back(row.tokens);
  }
  out.proprio = torch::cat(proprio);
  if (!tokens.empty()) out.tokens = torch::cat(tokens);
  return out;
}

PixelReplaySpec pixel_replay_spec(const PixelConfig& pixel, int64_t proprio_dim, int64_t action_dim) {
  PixelReplaySpec spec;
  spec.cameras = pixel.cameras;
  spec.image_size = pixel.image_size;
  spec.proprio_dim = proprio_dim;
  spec.action_dim = action_dim;
  spec.max_tokens = pixel.instruction ? envs::tasks::kInstructionTokens : 0;
  spec.frame_stack = pixel.frame_stack;
  spec.validate();
  return spec;
}

std::unique_ptr<envs::Env> make_pixel_env(const RunConfig& config) {
  envs::EnvOptions options;
  options.horizon = static_cast<int>(config.train.horizon);
  options.cameras = envs::pixel_task_cameras();
  options.image_width = options.image_height = static_cast<int>(config.pixel.image_size);
  return envs::make_env(config.task, options);
}

std::vector<PixelDemo> load_libero_pixel_demos(const std::string& path, const std::string& task,
                                               const PixelConfig& pixel, const std::vector<int64_t>& only) {
  envs::dataset::require_layout(path, envs::dataset::Layout::Libero, task);
  envs::dataset::LiberoReader reader(path);
  const auto& info = envs::pixel_task_info(task);
  if (reader.instruction() != info.instruction) {
    throw std::invalid_argument(fmt::format("'{}' holds demos of \"{}\" but task {} is \"{}\"", path,
                                            reader.instruction(), task, info.instruction));
  }
  const auto tokens = torch::tensor(envs::tasks::tokenize_instruction(info.instruction), torch::kLong);
  std::vector<std::string> names;
  for (int64_t k : only) {
    if (k < 0 || k >= static_cast<int64_t>(reader.demo_names().size()))
      throw std::invalid_argument(fmt::format("'{}' has {} demos, no demo at position {}", path, reader.demo_names().size(), k));
    names.push_back(reader.demo_names()[static_cast<size_t>(k)]);
  }
  std::vector<PixelDemo> demos;
  for (const auto& name : only.empty() ? reader.demo_names() : names) {
    const auto demo = reader.read_demo(name);
    PixelDemo out;
    out.name = name;
    auto tensor_of = [&](const envs::dataset::Array& a, const std::string& what) {
      if (a.is_image()) {
        std::vector<int64_t> shape(a.shape.begin(), a.shape.end());
        return torch::from_blob(const_cast<uint8_t*>(a.u8.data()), shape, torch::kUInt8).clone();
      }
      if (a.shape.size() > 2 || a.f64.empty())
        throw std::invalid_argument(fmt::format("'{}' {}: {} is not a [T, d] array", path, name, what));
      return torch::tensor(a.f64, torch::kFloat64).reshape({static_cast<int64_t>(a.rows()), -1}).to(torch::kFloat32);
    };
    auto obs_array = [&](const std::string& key) -> const envs::dataset::Array& {
      const auto it = demo.obs.find(key);
      if (it == demo.obs.end()) throw std::invalid_argument(fmt::format("'{}' {}: no obs/{}", path, name, key));
      return it->second;
    };
    for (const auto& camera : pixel.cameras) out.images.push_back(resize_images(tensor_of(obs_array(camera), camera), pixel.image_size));
    std::vector<torch::Tensor> proprio;
    for (const auto& key : pixel.proprio_keys) proprio.push_back(tensor_of(obs_array(key), "obs/" + key));
    out.proprio = torch::cat(proprio, 1);
    out.actions = tensor_of(demo.actions, "actions");
    out.rewards = torch::tensor(demo.rewards, torch::kFloat64).to(torch::kFloat32);
    out.dones = torch::tensor(demo.dones, torch::kLong).to(torch::kFloat32);
    if (pixel.instruction) out.tokens = tokens;
    demos.push_back(std::move(out));
  }
  return demos;
}

TrainSummary train_pixel(const RunConfig& config, const TrainOptions& options) {
  const auto& tc = config.train;
  const fs::path run_dir = fs::path(config.runs_dir) / config.run_name();
  auto env = make_pixel_env(config);
  const auto first = pixel_observation(env->reset(0), config.pixel);
  const int64_t proprio_dim = first.proprio.size(1), action_dim = env->action_dim();

  PixelAgent agent = naming_out_of_memory("the network sizes (critic.*, actor.*, flow.*, edit.*, pixel.*)",
                                         [&] { return PixelAgent(config, proprio_dim, action_dim); });
  PixelSearchPolicy policy(agent, config, proprio_dim, action_dim);  // the search only chooses actions
  const auto spec = pixel_replay_spec(config.pixel, proprio_dim, action_dim);
  PixelReplayBuffer replay = naming_out_of_memory("replay.capacity (or pixel.image_size)", [&] {
    return PixelReplayBuffer(spec, config.replay.capacity, config.replay.offline_ratio);
  });
  if (!config.replay.offline_data.empty())
    replay.set_offline(load_libero_pixel_demos(config.replay.offline_data, config.task, config.pixel));

  int64_t env_steps = 0, updates = 0, episodes = 0;
  int64_t next_checkpoint = tc.checkpoint_every > 0 ? tc.checkpoint_every : -1;
  std::vector<double> resumed_success;  // the recent-success window of a resumed run
  std::unique_ptr<RunMetrics> metrics;   // opened once the run folder exists
  auto save_checkpoint = [&] {
    save_run_checkpoint(run_dir.string(), RunKind::Pixel, {env_steps, updates, episodes, metrics->recent_success()},
                        config, [&](torch::serialize::OutputArchive& archive) {
                          agent.save(archive);
                          replay.save(archive);
                        });
  };
  std::optional<UnstartedRunCleanup> cleanup;  // a new run that fails to start leaves nothing
  if (options.resume) {
    const auto counters = load_run_checkpoint(run_dir.string(), RunKind::Pixel, [&](torch::serialize::InputArchive& archive) {
      agent.load(archive);
      replay.load(archive);
    });
    env_steps = counters.env_steps;
    updates = counters.updates;
    episodes = counters.episodes;
    resumed_success = counters.recent_success;
    next_checkpoint = tc.checkpoint_every > 0 ? (env_steps / tc.checkpoint_every + 1) * tc.checkpoint_every : -1;
    truncate_metrics_after(run_dir.string(), env_steps);
  } else {
    start_run_folder(run_dir.string(), config);
    cleanup.emplace(run_dir.string());
  }
  metrics = std::make_unique<RunMetrics>(run_dir.string());
  metrics->set_recent_success(resumed_success);
  TrainSummary summary;
  summary.run_dir = run_dir.string();
  EvalOptions eval_options;
  eval_options.episodes = static_cast<int>(tc.eval_episodes);
  eval_options.parallel = static_cast<int>(tc.eval_parallel);
  auto run_eval = [&] {
    FirstEpisodeFrames first_episode;
    const auto result = evaluate_pixel(policy, config, eval_options, tc.eval_video ? &first_episode : nullptr);
    metrics->write_eval(env_steps, result);
    metrics->write_eval_frames(env_steps, first_episode.frames());
    summary.last_eval = result;
  };

  ProgressLine progress(tc.progress, tc.env_steps, env_steps, updates);
  Metrics last_update;
  bool running = false;
  models::PixelObservation stacked;  // the latest frame with its history: what the agent sees
  FrameHistory history(config.pixel.frame_stack);
  PixelBatch batch = allocate_pixel_batch(spec, tc.batch * tc.utd);  // reused: no per-step allocation
  for (;;) {
    if (!running) {
      if (env_steps >= tc.env_steps) break;
      const uint64_t episode_seed = static_cast<uint64_t>(config.seed) * 1'000'003ULL + static_cast<uint64_t>(episodes);
      const auto initial = pixel_observation(env->reset(episode_seed), config.pixel);
      replay.begin_episode(0, initial);
      stacked = history.start(initial);
      running = true;
    }
    const auto action = policy.act(stacked, ActMode::Sample).to(torch::kCPU);
    auto step = env->step(action_values(action[0]));
    ++env_steps;
    if (!step.unstable) {
      const auto next = pixel_observation(step.obs, config.pixel);
      replay.add_step(0, action[0].to(torch::kFloat32), step.reward, step.terminated, next);
      stacked = history.push(next);
    }
    if (env_steps >= tc.start_steps) {
      last_update = naming_out_of_memory("train.batch (x train.utd) or the network sizes", [&] {
        replay.sample_into(tc.batch, tc.utd, agent.generator(), batch);
        return agent.update(batch, tc.utd);
      });
      updates += tc.utd;
    }
    const bool episode_over = step.terminated || step.truncated || step.unstable;
    if (episode_over) {
      running = false;
      ++episodes;
      metrics->episode_ended(step.success);
    }
    if (env_steps % tc.log_every == 0) metrics->write_training(env_steps, episodes, updates, last_update, progress);
    if (tc.eval_every > 0 && env_steps % tc.eval_every == 0) run_eval();
    if (episode_over && next_checkpoint > 0 && env_steps >= next_checkpoint) {
      save_checkpoint();
      next_checkpoint = (env_steps / tc.checkpoint_every + 1) * tc.checkpoint_every;
    }
    progress.update(env_steps, updates, summary.last_eval ? summary.last_eval->success_rate : -1, episodes);
  }
  progress.finish();
  if (tc.eval_every == 0) run_eval();
  save_checkpoint();
  summary.env_steps = env_steps;
  summary.updates = updates;
  summary.episodes = episodes;
  return summary;
}

void export_pixel_run(const std::string& run_dir, const std::string& out) {
  const auto config = load_run_config_for_resume(run_dir, {});
  auto env = make_pixel_env(config);
  const auto first = pixel_observation(env->reset(0), config.pixel);
  const int64_t proprio_dim = first.proprio.size(1), action_dim = env->action_dim();
  PixelAgent agent(config, proprio_dim, action_dim);
  load_run_checkpoint(run_dir, RunKind::Pixel, [&](torch::serialize::InputArchive& archive) { agent.load(archive); });
  ExportMetadata metadata{agent.inner().kind(), config.task, config.pixel.cameras, proprio_dim, action_dim};
  metadata.obs_keys.insert(metadata.obs_keys.end(), config.pixel.proprio_keys.begin(), config.pixel.proprio_keys.end());
  if (config.pixel.instruction) metadata.obs_keys.push_back("instruction_tokens");
  agent.export_policy(out, metadata);
}

}  // namespace qwm
