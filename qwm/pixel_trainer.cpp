#include "qwm/pixel_trainer.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <optional>

#include "envs/dataset/libero_dataset.h"
#include "envs/pixel_tasks.h"
#include "envs/tasks/libero_language.h"
#include "qwm/pixel_agent.h"
#include "qwm/pixel_search_policy.h"
#include "qwm/runtime.h"
#include "qwm/seed_schedule.h"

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

namespace {

// The file opened once; a file of another layout is refused naming the task that needs LIBERO's.
std::unique_ptr<envs::dataset::LiberoReader> open_libero_file(const std::string& path, const std::string& task) {
  try {
    return std::make_unique<envs::dataset::LiberoReader>(path);
  } catch (const std::invalid_argument&) {
    envs::dataset::require_layout(path, envs::dataset::Layout::Libero, task);  // throws when the layout is why
    throw;
  }
}

}  // namespace

std::vector<PixelDemo> load_libero_pixel_demos(const std::string& path, const std::string& task,
                                               const PixelConfig& pixel, const std::vector<int64_t>& only) {
  const auto file = open_libero_file(path, task);
  const auto& reader = *file;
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

namespace {

// The proprioception size of the env's observations under `pixel` (from its episode with seed 0).
int64_t proprio_dim_of(envs::Env& env, const PixelConfig& pixel) {
  return pixel_observation(env.reset(0), pixel).proprio.size(1);
}

// The loop of one pixel run: one env, a PixelAgent behind the search policy, the pixel replay;
// the run folder, counters, checkpoints, rows and progress are its RunSession's
// (qwm/run/run_session.h). A checkpoint waits for the end of the episode that crosses it.
class PixelTrainer {
 public:
  explicit PixelTrainer(const RunConfig& config);
  TrainSummary run(bool resume);

 private:
  void start_episode();
  bool step();  // one env step, stored and learnt from; whether it ended the episode
  void evaluate();
  void write_body(torch::serialize::OutputArchive& archive);

  const RunConfig& config_;
  const TrainConfig& tc_;
  std::unique_ptr<envs::Env> env_;
  const int64_t proprio_dim_, action_dim_;
  PixelAgent agent_;
  PixelSearchPolicy policy_;  // the search only chooses actions
  const PixelReplaySpec spec_;
  PixelReplayBuffer replay_;
  RunSession session_;
  Metrics last_update_;
  bool running_ = false;               // an episode is under way
  models::PixelObservation stacked_;   // the latest frame with its history: what the agent sees
  FrameHistory history_;
  PixelBatch batch_;                   // reused: no per-step allocation
};

PixelTrainer::PixelTrainer(const RunConfig& config)
    : config_(config),
      tc_(config.train),
      env_(make_pixel_env(config)),
      proprio_dim_(proprio_dim_of(*env_, config.pixel)),
      action_dim_(env_->action_dim()),
      agent_(naming_out_of_memory("the network sizes (critic.*, actor.*, flow.*, edit.*, pixel.*)",
                                  [&] { return PixelAgent(config, proprio_dim_, action_dim_); })),
      policy_(agent_, config, proprio_dim_, action_dim_),
      spec_(pixel_replay_spec(config.pixel, proprio_dim_, action_dim_)),
      replay_(naming_out_of_memory("replay.capacity (or pixel.image_size)", [&] {
        return PixelReplayBuffer(spec_, config.replay.capacity, config.replay.offline_ratio);
      })),
      session_(config, RunKind::Pixel),
      history_(config.pixel.frame_stack) {
  if (!config.replay.offline_data.empty())
    replay_.set_offline(load_libero_pixel_demos(config.replay.offline_data, config.task, config.pixel));
}

void PixelTrainer::write_body(torch::serialize::OutputArchive& archive) {
  agent_.save(archive);
  replay_.save(archive);
}

// The e-th episode of the run resets with seed_of(seed, episodes, e), as the state trainer's.
void PixelTrainer::start_episode() {
  const uint64_t seed = seed_of(static_cast<uint64_t>(config_.seed), SeedStream::episodes(),
                                static_cast<uint64_t>(session_.episodes()));
  const auto initial = pixel_observation(env_->reset(seed), config_.pixel);
  replay_.begin_episode(0, initial);
  stacked_ = history_.start(initial);
  running_ = true;
}

bool PixelTrainer::step() {
  const auto action = policy_.act(stacked_, ActMode::Sample).to(torch::kCPU);
  auto step = env_->step(action_values(action[0]));
  session_.count_env_step();
  if (!step.unstable) {
    const auto next = pixel_observation(step.obs, config_.pixel);
    replay_.add_step(0, action[0].to(torch::kFloat32), step.reward, step.terminated, next);
    stacked_ = history_.push(next);
  }
  if (session_.env_steps() >= tc_.start_steps) {
    last_update_ = naming_out_of_memory("train.batch (x train.utd) or the network sizes", [&] {
      replay_.sample_into(tc_.batch, tc_.utd, agent_.generator(), batch_);
      return agent_.update(batch_, tc_.utd);
    });
    session_.count_updates(tc_.utd);
  }
  const bool episode_over = step.terminated || step.truncated || step.unstable;
  if (episode_over) {
    running_ = false;
    session_.episode_ended(step.success);
  }
  return episode_over;
}

void PixelTrainer::evaluate() {
  EvalOptions options;
  options.episodes = static_cast<int>(tc_.eval_episodes);
  options.parallel = static_cast<int>(tc_.eval_parallel);
  FirstEpisodeFrames first_episode;
  session_.record_eval(evaluate_pixel(policy_, config_, options, tc_.eval_video ? &first_episode : nullptr),
                       [this](torch::serialize::OutputArchive& archive) { agent_.save(archive); });
  session_.metrics().write_eval_frames(session_.env_steps(), first_episode.frames());
}

TrainSummary PixelTrainer::run(bool resume) {
  session_.open(resume, [this](torch::serialize::InputArchive& archive) {
    agent_.load(archive);
    replay_.load(archive);
  });
  batch_ = allocate_pixel_batch(spec_, tc_.batch * tc_.utd);
  const auto write = [this](torch::serialize::OutputArchive& archive) { write_body(archive); };
  for (;;) {
    if (!running_) {
      if (session_.env_steps() >= tc_.env_steps) break;
      start_episode();
    }
    const bool episode_over = step();
    session_.after_steps(session_.env_steps() - 1, last_update_, [this] { evaluate(); });
    if (episode_over && session_.checkpoint_due()) session_.checkpoint(write);
  }
  return session_.finish([this] { evaluate(); }, write);
}

}  // namespace

TrainSummary train_pixel(const RunConfig& config, const TrainOptions& options) {
  return PixelTrainer(config).run(options.resume);
}

void export_pixel_run(const std::string& run_dir, const std::string& out, const std::string& checkpoint) {
  const auto config = load_run_config_for_resume(run_dir, {});
  auto env = make_pixel_env(config);
  const int64_t proprio_dim = proprio_dim_of(*env, config.pixel), action_dim = env->action_dim();
  PixelAgent agent(config, proprio_dim, action_dim);
  load_run_checkpoint(run_dir, RunKind::Pixel, [&](torch::serialize::InputArchive& archive) { agent.load(archive); },
                      checkpoint);
  ExportMetadata metadata{agent.inner().kind(), config.task, config.pixel.cameras, proprio_dim, action_dim};
  metadata.obs_keys.insert(metadata.obs_keys.end(), config.pixel.proprio_keys.begin(), config.pixel.proprio_keys.end());
  if (config.pixel.instruction) metadata.obs_keys.push_back("instruction_tokens");
  agent.export_policy(out, metadata);
}

}  // namespace qwm
