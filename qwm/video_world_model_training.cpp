#include "qwm/video_world_model_training.h"

#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <torch/serialize.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <memory>

#include "qwm/distributed.h"
#include "qwm/gradient_buckets.h"
#include "qwm/run/training_checkpoint.h"
#include "qwm/seed_schedule.h"

namespace qwm {

namespace {

constexpr int64_t kVideoCheckpointMagic = 0x51574D56574D31;  // "QWMVWM1"

const auto kLong = torch::TensorOptions().dtype(torch::kLong);

// The frame indices of `demos` (indices into frames.demo_starts) from which `length` more frames
// follow inside the demo.
std::vector<int64_t> window_starts(const VideoFrames& frames, const std::vector<int64_t>& demos, int64_t length) {
  std::vector<int64_t> starts;
  for (int64_t d : demos)
    for (int64_t t = 0; t + length < frames.demo_lengths[d]; ++t) starts.push_back(frames.demo_starts[d] + t);
  return starts;
}

std::vector<int64_t> demo_frames(const VideoFrames& frames, const std::vector<int64_t>& demos) {
  return window_starts(frames, demos, 0);
}

// split_video_demos drawing from `generator` (one process draws the split and then its batches
// from one generator).
VideoDemoSplit split_demos(int64_t demos, double validation_fraction, at::Generator& generator) {
  const auto order = torch::randperm(demos, generator, kLong);
  const int64_t held_out =
      validation_fraction > 0 && demos >= 2
          ? std::clamp<int64_t>(std::llround(validation_fraction * static_cast<double>(demos)), 1, demos - 1)
          : 0;
  VideoDemoSplit split;
  for (int64_t i = 0; i < demos; ++i) (i < held_out ? split.validation : split.train).push_back(order[i].item<int64_t>());
  return split;
}

void check_frames(const VideoFrames& frames, const VideoWorldModelTrainingOptions& options) {
  const auto& m = options.model;
  if (frames.demo_starts.size() < 2)
    throw std::invalid_argument(fmt::format("train-vwm: {} demos; at least 2 are needed (one is held out)",
                                            frames.demo_starts.size()));
  if (static_cast<int64_t>(frames.images.size()) != m.streams())
    throw std::invalid_argument(fmt::format("train-vwm: the data has {} camera streams, the model {}",
                                            frames.images.size(), m.streams()));
  for (size_t k = 0; k < frames.images.size(); ++k) {
    const auto& images = frames.images[k];
    if (images.dim() != 4 || images.size(1) != m.autoencoder.image_size || images.size(2) != m.autoencoder.image_size)
      throw std::invalid_argument(fmt::format("train-vwm: camera '{}' frames are {} x {}, the model's {} x {}",
                                              m.cameras[k], images.size(1), images.size(2), m.autoencoder.image_size,
                                              m.autoencoder.image_size));
  }
  const int64_t longest = *std::max_element(options.horizons.begin(), options.horizons.end());
  for (size_t d = 0; d < frames.demo_lengths.size(); ++d)
    if (frames.demo_lengths[d] < std::max(longest, options.clip_length) + 1)
      throw std::invalid_argument(fmt::format("train-vwm: demo {} has {} frames; the horizon {} and clip {} need {}", d,
                                              frames.demo_lengths[d], longest, options.clip_length,
                                              std::max(longest, options.clip_length) + 1));
}

}  // namespace

VideoFrames video_frames_from_demos(const std::vector<PixelDemo>& demos) {
  if (demos.empty()) throw std::invalid_argument("video frames: no demos");
  VideoFrames out;
  std::vector<std::vector<torch::Tensor>> images(demos.front().images.size());
  std::vector<torch::Tensor> proprio, actions, tokens;
  int64_t start = 0;
  for (const auto& demo : demos) {
    if (demo.images.size() != images.size())
      throw std::invalid_argument(fmt::format("video frames: demo '{}' has {} cameras, the first demo {}", demo.name,
                                              demo.images.size(), images.size()));
    const int64_t length = demo.images.front().size(0), steps = demo.actions.size(0);
    for (size_t k = 0; k < images.size(); ++k) images[k].push_back(demo.images[k]);
    proprio.push_back(demo.proprio.defined() ? demo.proprio.to(torch::kFloat32) : torch::zeros({length, 0}));
    auto a = torch::zeros({length, demo.actions.size(1)});
    a.narrow(0, 0, std::min(length, steps)).copy_(demo.actions.narrow(0, 0, std::min(length, steps)));
    actions.push_back(a);
    if (demo.tokens.defined()) tokens.push_back(demo.tokens.reshape({1, -1}).expand({length, -1}));
    out.demo_starts.push_back(start);
    out.demo_lengths.push_back(length);
    start += length;
  }
  for (auto& camera : images) out.images.push_back(torch::cat(camera));
  out.proprio = torch::cat(proprio);
  out.actions = torch::cat(actions);
  if (tokens.size() == demos.size()) out.tokens = torch::cat(tokens).to(torch::kLong);
  return out;
}

torch::Tensor encode_frames(models::VideoWorldModel& model, const VideoFrames& frames) {
  c10::InferenceMode guard;
  std::vector<torch::Tensor> chunks;
  for (int64_t f = 0; f < frames.frames(); f += 256) {
    const int64_t n = std::min<int64_t>(256, frames.frames() - f);
    models::PixelObservation obs;
    for (const auto& images : frames.images) obs.images.push_back(images.narrow(0, f, n));
    obs.proprio = frames.proprio.narrow(0, f, n);
    chunks.push_back(model->encode(obs).latents);
  }
  return torch::cat(chunks);
}

torch::Tensor stream_balance_weights(const torch::Tensor& latents, const torch::Tensor& starts, int64_t streams) {
  if (streams < 1 || latents.dim() != 4 || latents.size(1) % streams != 0 || starts.numel() == 0)
    throw std::invalid_argument(fmt::format("stream_balance_weights: latents [{}] do not split into {} streams, or no starts",
                                            fmt::join(latents.sizes(), ", "), streams));
  torch::NoGradGuard no_grad;  // not InferenceMode: the weights enter the loss's autograd graph
  const auto change = latents.index_select(0, starts + 1) - latents.index_select(0, starts);
  const auto inverse = 1.0 / change.pow(2).view({starts.numel(), streams, -1}).mean(std::vector<int64_t>{0, 2}).clamp_min(1e-8);
  return inverse / inverse.mean();
}

VideoDemoSplit split_video_demos(int64_t demos, double validation_fraction, uint64_t seed) {
  auto generator = at::detail::createCPUGenerator(seed);
  return split_demos(demos, validation_fraction, generator);
}

std::vector<int64_t> demos_of_rank(const VideoDemoSplit& split, int rank, int world_size) {
  if (static_cast<int64_t>(split.train.size()) < world_size)
    throw std::invalid_argument(fmt::format("train-vwm: {} training demos cannot be shared by {} processes",
                                            split.train.size(), world_size));
  std::vector<int64_t> mine;
  for (size_t i = static_cast<size_t>(rank); i < split.train.size(); i += static_cast<size_t>(world_size))
    mine.push_back(split.train[i]);
  if (rank == 0) mine.insert(mine.end(), split.validation.begin(), split.validation.end());
  return mine;
}

namespace {

// The model's options for these frames (proprio and action sizes from the data), after the checks
// that the data can train one (a shard's rank other than 0 may hold a single demo).
models::VideoWorldModelOptions checked_model_options(const VideoFrames& frames,
                                                     const VideoWorldModelTrainingOptions& options, const VideoShard* shard) {
  if (options.horizons.empty()) throw std::invalid_argument("train-vwm: no horizons to score");
  if (options.clip_length < 1) throw std::invalid_argument("train-vwm: clip_length must be >= 1");
  const bool rank_zero = shard == nullptr || shard->group == nullptr || shard->group->rank() == 0;
  if (shard == nullptr || rank_zero) check_frames(frames, options);
  auto model_options = options.model;
  model_options.proprio_dim = frames.proprio.size(1);
  model_options.action_dim = frames.actions.size(1);
  return model_options;
}

// One train_video_world_model call: the model, its two optimisers and the generator, the split and
// its windows, the checkpoint (qwm/run/training_checkpoint.h) and the two stages.
class VideoTrainer {
 public:
  VideoTrainer(const VideoFrames& frames, const VideoWorldModelTrainingOptions& options, std::string checkpoint_path,
               VideoTrainingReport& report, const std::function<void(const VideoTrainingProgress&)>& progress,
               const VideoShard* shard);
  models::VideoWorldModel run(bool resume);

 private:
  models::VideoWorldModel make_model();
  void restart_generator(int64_t steps_done);
  void choose_windows();
  const std::vector<int64_t>& validation_demos() const { return split_.validation.empty() ? split_.train : split_.validation; }
  void save();
  void resume();
  std::unique_ptr<GradientBuckets> averaged_over_ranks(std::vector<torch::Tensor> parameters);
  void report_progress(const char* stage, int64_t at, int64_t total, double loss, const OpenLoopQuality* quality = nullptr);
  void train_autoencoders();
  void set_statistics();
  void encode_frozen();
  void train_dynamics();
  void dynamics_step(GradientBuckets* buckets);
  OpenLoopQuality evaluate();
  void finish_report();

  const VideoFrames& frames_;
  const VideoWorldModelTrainingOptions& options_;
  const std::string checkpoint_path_;
  VideoTrainingReport& report_;
  const std::function<void(const VideoTrainingProgress&)>& progress_;
  const VideoShard* const shard_;
  ProcessGroup* const group_;
  const int rank_;
  const std::chrono::steady_clock::time_point started_;
  const models::VideoWorldModelOptions model_options_;
  models::VideoWorldModel model_;
  at::Generator generator_;
  VideoDemoSplit split_;
  torch::Tensor train_frames_, train_starts_;  // frame indices of the training demos; clip starts
  std::vector<int64_t> validation_starts_;
  torch::optim::Adam autoencoder_optimizer_, optimizer_;
  int64_t autoencoder_step_ = 0, step_ = 0;
  torch::Tensor latents_, stream_weights_;  // stage 2: the latent cache, the streams' loss weights
};

VideoTrainer::VideoTrainer(const VideoFrames& frames, const VideoWorldModelTrainingOptions& options,
                           std::string checkpoint_path, VideoTrainingReport& report,
                           const std::function<void(const VideoTrainingProgress&)>& progress, const VideoShard* shard)
    : frames_(frames),
      options_(options),
      checkpoint_path_(std::move(checkpoint_path)),
      report_(report),
      progress_(progress),
      shard_(shard),
      group_(shard != nullptr ? shard->group : nullptr),
      rank_(group_ != nullptr ? group_->rank() : 0),
      started_(std::chrono::steady_clock::now()),
      model_options_(checked_model_options(frames, options, shard)),
      model_(make_model()),
      generator_(at::detail::createCPUGenerator(options.seed + 1)),
      autoencoder_optimizer_(model_->autoencoder_parameters(), torch::optim::AdamOptions(options.autoencoder_lr)),
      optimizer_(model_->dynamics_parameters(), torch::optim::AdamOptions(options.lr)) {
  choose_windows();
}

models::VideoWorldModel VideoTrainer::make_model() {
  torch::manual_seed(options_.seed);  // the weights' initialisation
  models::VideoWorldModel model(model_options_);
  if (group_ != nullptr) group_->broadcast(model->parameters());  // rank 0's initial weights everywhere
  return model;
}

// Several processes: each rank draws its own batches, from a seed of the run, the rank and the
// steps done, restarted at every checkpoint (so a resume needs no other rank's generator).
void VideoTrainer::restart_generator(int64_t steps_done) {
  if (group_ != nullptr)
    generator_.set_current_seed(
        seed_of(options_.seed, SeedStream::video_batches(rank_), static_cast<uint64_t>(steps_done)));
}

// Whole demos held out (validation_fraction 0: the training demos are scored), the training
// frames and clip starts, and at most eval_windows held-out windows.
void VideoTrainer::choose_windows() {
  split_ = shard_ != nullptr ? shard_->local
                             : split_demos(static_cast<int64_t>(frames_.demo_starts.size()), options_.validation_fraction,
                                           generator_);
  restart_generator(0);
  train_frames_ = torch::tensor(demo_frames(frames_, split_.train), kLong);
  train_starts_ = torch::tensor(window_starts(frames_, split_.train, options_.clip_length), kLong);
  const int64_t longest = *std::max_element(options_.horizons.begin(), options_.horizons.end());
  validation_starts_ = window_starts(frames_, validation_demos(), longest);
  if (static_cast<int64_t>(validation_starts_.size()) <= options_.eval_windows) return;
  const auto pick = torch::randperm(static_cast<int64_t>(validation_starts_.size()), generator_, kLong)
                        .narrow(0, 0, options_.eval_windows);
  std::vector<int64_t> chosen;
  for (int64_t i = 0; i < pick.numel(); ++i) chosen.push_back(validation_starts_[pick[i].item<int64_t>()]);
  std::sort(chosen.begin(), chosen.end());
  validation_starts_ = chosen;
}

void VideoTrainer::save() {
  restart_generator(autoencoder_step_ + step_);
  if (rank_ != 0) return;
  save_training_checkpoint(checkpoint_path_, [&](torch::serialize::OutputArchive& archive) {
    torch::serialize::OutputArchive model_archive, ae_archive, dynamics_archive;
    archive.write("magic", torch::tensor(kVideoCheckpointMagic));
    archive.write("counters", torch::tensor({autoencoder_step_, step_}, kLong));
    archive.write("generator", generator_.get_state());
    model_->save(model_archive);
    autoencoder_optimizer_.save(ae_archive);
    optimizer_.save(dynamics_archive);
    archive.write("model", model_archive);
    archive.write("autoencoder_optimizer", ae_archive);
    archive.write("optimizer", dynamics_archive);
  });
}

void VideoTrainer::resume() {
  torch::serialize::InputArchive model_archive, ae_archive, dynamics_archive;
  torch::Tensor magic, counters, state;
  read_training_checkpoint(checkpoint_path_, "train-vwm", [&](torch::serialize::InputArchive& archive) {
    archive.read("magic", magic);
    archive.read("counters", counters);
    archive.read("generator", state);
    archive.read("model", model_archive);
    archive.read("autoencoder_optimizer", ae_archive);
    archive.read("optimizer", dynamics_archive);
  });
  if (!has_magic(magic, kVideoCheckpointMagic))
    throw std::runtime_error(fmt::format("'{}' is not a train-vwm checkpoint", checkpoint_path_));
  load_training_state(checkpoint_path_, "train-vwm", [&] {
    model_->load(model_archive);
    autoencoder_optimizer_.load(ae_archive);
    optimizer_.load(dynamics_archive);
  });
  autoencoder_step_ = counters[0].item<int64_t>();
  step_ = counters[1].item<int64_t>();
  generator_.set_state(state);
  restart_generator(autoencoder_step_ + step_);
}

// Gradients averaged over the ranks (none with one process).
std::unique_ptr<GradientBuckets> VideoTrainer::averaged_over_ranks(std::vector<torch::Tensor> parameters) {
  if (group_ == nullptr) return nullptr;
  return std::make_unique<GradientBuckets>(*group_, std::move(parameters), options_.bucket_kb * 1024);
}

void VideoTrainer::report_progress(const char* stage, int64_t at, int64_t total, double loss,
                                   const OpenLoopQuality* quality) {
  if (progress_) progress_({stage, at, total, loss, quality});
}

// Stage 1: the autoencoders, by reconstruction of random training frames.
void VideoTrainer::train_autoencoders() {
  model_->train();
  auto buckets = averaged_over_ranks(model_->autoencoder_parameters());
  while (autoencoder_step_ < options_.autoencoder_steps) {
    const auto index =
        train_frames_.index_select(0, torch::randint(train_frames_.size(0), {options_.batch}, generator_, kLong));
    torch::Tensor loss = torch::zeros({});
    for (int64_t k = 0; k < model_options_.streams(); ++k)
      loss = loss + model_->autoencoder(k)->reconstruction_loss(frames_.images[k].index_select(0, index));
    autoencoder_optimizer_.zero_grad();
    loss.backward();
    if (buckets) buckets->finish();
    autoencoder_optimizer_.step();
    ++autoencoder_step_;
    report_.autoencoder_loss = loss.item<double>();
    if (autoencoder_step_ % 50 == 0 || autoencoder_step_ == options_.autoencoder_steps)
      report_progress("autoencoder", autoencoder_step_, options_.autoencoder_steps, report_.autoencoder_loss);
    if (options_.checkpoint_every > 0 && autoencoder_step_ % options_.checkpoint_every == 0) save();
  }
  if (step_ == 0) set_statistics();
}

// The statistics of the finished autoencoders and of the proprioception.
void VideoTrainer::set_statistics() {
  const int64_t n = std::min<int64_t>(2048, train_frames_.size(0));
  const auto sample = train_frames_.index_select(0, torch::randperm(train_frames_.size(0), generator_, kLong).narrow(0, 0, n));
  for (int64_t k = 0; k < model_options_.streams(); ++k)
    model_->autoencoder(k)->set_latent_statistics(frames_.images[k].index_select(0, sample));
  const auto starts = torch::tensor(window_starts(frames_, split_.train, 1), kLong);
  model_->set_proprio_statistics(frames_.proprio.index_select(0, starts), frames_.proprio.index_select(0, starts + 1));
  if (group_ != nullptr) group_->all_reduce_mean(model_->buffers());  // the mean of the shards' statistics
}

// The autoencoders frozen from here on, every frame encoded once into the latent cache.
void VideoTrainer::encode_frozen() {
  for (auto& p : model_->autoencoder_parameters()) p.requires_grad_(false);
  latents_ = encode_frames(model_, frames_);
  if (options_.balance_streams) stream_weights_ = stream_balance_weights(latents_, train_starts_, model_options_.streams());
  if (group_ != nullptr && stream_weights_.defined()) group_->all_reduce_mean({stream_weights_});  // still mean 1
}

OpenLoopQuality VideoTrainer::evaluate() {
  return open_loop_quality(model_, frames_, latents_, validation_starts_, options_.horizons, options_.seed + 2);
}

// Stage 2: the denoiser and the proprio head on clips of the latent cache.
void VideoTrainer::train_dynamics() {
  auto buckets = averaged_over_ranks(model_->dynamics_parameters());
  while (step_ < options_.steps) {
    dynamics_step(buckets.get());
    const bool evaluate_now = rank_ == 0 && options_.eval_every > 0 && step_ % options_.eval_every == 0 && step_ < options_.steps;
    if (evaluate_now) {
      const auto quality = evaluate();
      report_progress("dynamics", step_, options_.steps, report_.loss, &quality);
    } else if (step_ % 50 == 0 || step_ == options_.steps) {
      report_progress("dynamics", step_, options_.steps, report_.loss);
    }
    if (options_.checkpoint_every > 0 && step_ % options_.checkpoint_every == 0) save();
  }
}

void VideoTrainer::dynamics_step(GradientBuckets* buckets) {
  const auto starts = train_starts_.index_select(0, torch::randint(train_starts_.size(0), {options_.batch}, generator_, kLong));
  models::VideoState context = video_state_at(frames_, latents_, starts);
  torch::Tensor loss = torch::zeros({});
  for (int64_t i = 0; i < options_.clip_length; ++i) {
    const auto next = video_state_at(frames_, latents_, starts + (i + 1));
    auto part = model_->loss(context, frames_.actions.index_select(0, starts + i), next, generator_, stream_weights_);
    loss = loss + part.total / static_cast<double>(options_.clip_length);
    context = part.prediction;  // the next step of the clip starts from the model's own frame
  }
  optimizer_.zero_grad();
  loss.backward();
  if (buckets) buckets->finish();
  torch::nn::utils::clip_grad_norm_(model_->dynamics_parameters(), 1.0);
  optimizer_.step();
  ++step_;
  report_.loss = loss.item<double>();
}

// The report's counts (every rank), then on rank 0 the held-out quality and reconstruction.
void VideoTrainer::finish_report() {
  report_.validation_starts = validation_starts_;
  const auto& whole = shard_ != nullptr ? shard_->whole : split_;
  report_.train_demos = static_cast<int64_t>(whole.train.size());
  report_.validation_demos = static_cast<int64_t>(whole.validation.size());
  auto frames_trained = torch::tensor({train_frames_.size(0)}, torch::kFloat32);
  if (group_ != nullptr) group_->start_all_reduce_sum(frames_trained)();
  report_.train_frames = static_cast<int64_t>(frames_trained.item<double>());
  report_.autoencoder_steps = autoencoder_step_;
  report_.steps = step_;
  if (rank_ != 0) return;  // rank 0 alone evaluates and reports
  report_.quality = evaluate();
  c10::InferenceMode guard;
  const auto held = torch::tensor(demo_frames(frames_, validation_demos()), kLong);
  const auto index = held.narrow(0, 0, std::min<int64_t>(256, held.size(0)));
  report_.reconstruction_psnr.clear();
  for (int64_t k = 0; k < model_options_.streams(); ++k) {
    auto& autoencoder = model_->autoencoder(k);
    const auto images = frames_.images[k].index_select(0, index);
    report_.reconstruction_psnr.push_back(mean_psnr(autoencoder->decode(autoencoder->encode(images)), images));
  }
}

models::VideoWorldModel VideoTrainer::run(bool resume) {
  if (resume) this->resume();
  train_autoencoders();
  encode_frozen();
  train_dynamics();
  save();
  finish_report();
  if (rank_ != 0) return model_;
  report_.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  if (progress_) progress_({"done", step_, options_.steps, report_.loss, &report_.quality});
  return model_;
}

}  // namespace

models::VideoWorldModel train_video_world_model(const VideoFrames& frames, const VideoWorldModelTrainingOptions& options,
                                                const std::string& checkpoint_path, bool resume,
                                                VideoTrainingReport& report,
                                                const std::function<void(const VideoTrainingProgress&)>& progress,
                                                const VideoShard* shard) {
  return VideoTrainer(frames, options, checkpoint_path, report, progress, shard).run(resume);
}

}  // namespace qwm
