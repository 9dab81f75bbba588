#include "qwm/video_world_model_training.h"

#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <torch/serialize.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <numeric>
#include <memory>

#include "models/atomic_file.h"
#include "models/zip_check.h"
#include "qwm/distributed.h"
#include "qwm/gradient_buckets.h"

namespace fs = std::filesystem;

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

models::VideoWorldModel train_video_world_model(const VideoFrames& frames, const VideoWorldModelTrainingOptions& options,
                                                const std::string& checkpoint_path, bool resume,
                                                VideoTrainingReport& report,
                                                const std::function<void(const VideoTrainingProgress&)>& progress,
                                                const VideoShard* shard) {
  if (options.horizons.empty()) throw std::invalid_argument("train-vwm: no horizons to score");
  if (options.clip_length < 1) throw std::invalid_argument("train-vwm: clip_length must be >= 1");
  ProcessGroup* group = shard != nullptr ? shard->group : nullptr;
  const int rank = group != nullptr ? group->rank() : 0;
  const bool rank_zero = rank == 0;
  if (shard == nullptr || rank_zero) check_frames(frames, options);  // a shard may hold a single demo
  const auto started = std::chrono::steady_clock::now();
  auto model_options = options.model;
  model_options.proprio_dim = frames.proprio.size(1);
  model_options.action_dim = frames.actions.size(1);
  torch::manual_seed(options.seed);  // the weights' initialisation
  models::VideoWorldModel model(model_options);
  if (group != nullptr) group->broadcast(model->parameters());  // rank 0's initial weights everywhere
  auto generator = at::detail::createCPUGenerator(options.seed + 1);
  // Several processes: each rank draws its own batches, from a seed of the run, the rank and the
  // steps done, restarted at every checkpoint (so a resume needs no other rank's generator).
  auto restart_generator = [&](int64_t steps_done) {
    if (group != nullptr) generator.set_current_seed(options.seed * 1000003 + static_cast<uint64_t>(rank) * 1000000007ull +
                                                     static_cast<uint64_t>(steps_done));
  };
  // Whole demos held out (validation_fraction 0: the training demos are scored).
  const auto split = shard != nullptr ? shard->local
                                      : split_demos(static_cast<int64_t>(frames.demo_starts.size()),
                                                    options.validation_fraction, generator);
  restart_generator(0);
  const auto& train_demos = split.train;
  const auto& validation_demos = split.validation.empty() ? split.train : split.validation;
  const auto train_frames = torch::tensor(demo_frames(frames, train_demos), kLong);
  const auto train_starts = torch::tensor(window_starts(frames, train_demos, options.clip_length), kLong);
  const int64_t longest = *std::max_element(options.horizons.begin(), options.horizons.end());
  auto validation_starts = window_starts(frames, validation_demos, longest);
  if (static_cast<int64_t>(validation_starts.size()) > options.eval_windows) {
    const auto pick = torch::randperm(static_cast<int64_t>(validation_starts.size()), generator, kLong)
                          .narrow(0, 0, options.eval_windows);
    std::vector<int64_t> chosen;
    for (int64_t i = 0; i < pick.numel(); ++i) chosen.push_back(validation_starts[pick[i].item<int64_t>()]);
    std::sort(chosen.begin(), chosen.end());
    validation_starts = chosen;
  }

  torch::optim::Adam autoencoder_optimizer(model->autoencoder_parameters(),
                                           torch::optim::AdamOptions(options.autoencoder_lr));
  torch::optim::Adam optimizer(model->dynamics_parameters(), torch::optim::AdamOptions(options.lr));
  int64_t autoencoder_step = 0, step = 0;
  auto save = [&] {
    restart_generator(autoencoder_step + step);
    if (!rank_zero) return;
    torch::serialize::OutputArchive archive, model_archive, ae_archive, dynamics_archive;
    archive.write("magic", torch::tensor(kVideoCheckpointMagic));
    archive.write("counters", torch::tensor({autoencoder_step, step}, kLong));
    archive.write("generator", generator.get_state());
    model->save(model_archive);
    autoencoder_optimizer.save(ae_archive);
    optimizer.save(dynamics_archive);
    archive.write("model", model_archive);
    archive.write("autoencoder_optimizer", ae_archive);
    archive.write("optimizer", dynamics_archive);
    fs::create_directories(fs::path(checkpoint_path).parent_path());
    save_archive_atomically(archive, checkpoint_path);
  };
  if (resume) {
    torch::serialize::InputArchive archive, model_archive, ae_archive, dynamics_archive;
    torch::Tensor magic, counters, state;
    try {
      models::load_checked_archive(archive, checkpoint_path);
      archive.read("magic", magic);
      archive.read("counters", counters);
      archive.read("generator", state);
      archive.read("model", model_archive);
      archive.read("autoencoder_optimizer", ae_archive);
      archive.read("optimizer", dynamics_archive);
    } catch (const models::ZipCheckError& e) {  // our zip check: the first bad entry (docs/reliability.md)
      throw std::runtime_error(fmt::format("train-vwm checkpoint {}", e.what()));
    } catch (const std::exception&) {  // c10::Error, and torch::jit::ErrorReport from a damaged code/ record
      throw std::runtime_error(fmt::format("'{}' is missing, corrupt or not a train-vwm checkpoint", checkpoint_path));
    }
    if (magic.item<int64_t>() != kVideoCheckpointMagic)
      throw std::runtime_error(fmt::format("'{}' is not a train-vwm checkpoint", checkpoint_path));
    try {
      model->load(model_archive);
      autoencoder_optimizer.load(ae_archive);
      optimizer.load(dynamics_archive);
    } catch (const c10::Error& e) {
      throw std::runtime_error(fmt::format("train-vwm checkpoint '{}' does not match these options: {}", checkpoint_path,
                                           e.what_without_backtrace()));
    }
    autoencoder_step = counters[0].item<int64_t>();
    step = counters[1].item<int64_t>();
    generator.set_state(state);
    restart_generator(autoencoder_step + step);
  }
  auto report_progress = [&](const char* stage, int64_t at, int64_t total, double loss,
                             const OpenLoopQuality* quality = nullptr) {
    if (progress) progress({stage, at, total, loss, quality});
  };

  // Gradients averaged over the ranks (none with one process).
  auto averaged_over_ranks = [&](std::vector<torch::Tensor> parameters) -> std::unique_ptr<GradientBuckets> {
    if (group == nullptr) return nullptr;
    return std::make_unique<GradientBuckets>(*group, std::move(parameters), options.bucket_kb * 1024);
  };

  // Stage 1: the autoencoders, by reconstruction of random training frames.
  model->train();
  auto autoencoder_buckets = averaged_over_ranks(model->autoencoder_parameters());
  while (autoencoder_step < options.autoencoder_steps) {
    const auto index = train_frames.index_select(0, torch::randint(train_frames.size(0), {options.batch}, generator, kLong));
    torch::Tensor loss = torch::zeros({});
    for (int64_t k = 0; k < model_options.streams(); ++k)
      loss = loss + model->autoencoder(k)->reconstruction_loss(frames.images[k].index_select(0, index));
    autoencoder_optimizer.zero_grad();
    loss.backward();
    if (autoencoder_buckets) autoencoder_buckets->finish();
    autoencoder_optimizer.step();
    ++autoencoder_step;
    report.autoencoder_loss = loss.item<double>();
    if (autoencoder_step % 50 == 0 || autoencoder_step == options.autoencoder_steps)
      report_progress("autoencoder", autoencoder_step, options.autoencoder_steps, report.autoencoder_loss);
    if (options.checkpoint_every > 0 && autoencoder_step % options.checkpoint_every == 0) save();
  }
  if (step == 0) {  // the statistics of the finished autoencoders and of the proprioception
    const int64_t n = std::min<int64_t>(2048, train_frames.size(0));
    const auto sample = train_frames.index_select(0, torch::randperm(train_frames.size(0), generator, kLong).narrow(0, 0, n));
    for (int64_t k = 0; k < model_options.streams(); ++k)
      model->autoencoder(k)->set_latent_statistics(frames.images[k].index_select(0, sample));
    const auto starts = torch::tensor(window_starts(frames, train_demos, 1), kLong);
    model->set_proprio_statistics(frames.proprio.index_select(0, starts), frames.proprio.index_select(0, starts + 1));
    if (group != nullptr) group->all_reduce_mean(model->buffers());  // the mean of the shards' statistics
  }
  autoencoder_buckets.reset();
  for (auto& p : model->autoencoder_parameters()) p.requires_grad_(false);  // frozen from here on
  const auto latents = encode_frames(model, frames);
  auto stream_weights = options.balance_streams
                            ? stream_balance_weights(latents, train_starts, model_options.streams())
                            : torch::Tensor();
  if (group != nullptr && stream_weights.defined()) group->all_reduce_mean({stream_weights});  // still mean 1

  // Stage 2: the denoiser and the proprio head on clips of the latent cache.
  auto dynamics_buckets = averaged_over_ranks(model->dynamics_parameters());
  auto evaluate = [&] {
    return open_loop_quality(model, frames, latents, validation_starts, options.horizons, options.seed + 2);
  };
  while (step < options.steps) {
    const auto starts = train_starts.index_select(0, torch::randint(train_starts.size(0), {options.batch}, generator, kLong));
    models::VideoState context = video_state_at(frames, latents, starts);
    torch::Tensor loss = torch::zeros({});
    for (int64_t i = 0; i < options.clip_length; ++i) {
      const auto next = video_state_at(frames, latents, starts + (i + 1));
      auto part = model->loss(context, frames.actions.index_select(0, starts + i), next, generator, stream_weights);
      loss = loss + part.total / static_cast<double>(options.clip_length);
      context = part.prediction;  // the next step of the clip starts from the model's own frame
    }
    optimizer.zero_grad();
    loss.backward();
    if (dynamics_buckets) dynamics_buckets->finish();
    torch::nn::utils::clip_grad_norm_(model->dynamics_parameters(), 1.0);
    optimizer.step();
    ++step;
    report.loss = loss.item<double>();
    const bool evaluate_now =
        rank_zero && options.eval_every > 0 && step % options.eval_every == 0 && step < options.steps;
    if (evaluate_now) {
      const auto quality = evaluate();
      report_progress("dynamics", step, options.steps, report.loss, &quality);
    } else if (step % 50 == 0 || step == options.steps) {
      report_progress("dynamics", step, options.steps, report.loss);
    }
    if (options.checkpoint_every > 0 && step % options.checkpoint_every == 0) save();
  }
  save();

  report.validation_starts = validation_starts;
  const auto& whole = shard != nullptr ? shard->whole : split;
  report.train_demos = static_cast<int64_t>(whole.train.size());
  report.validation_demos = static_cast<int64_t>(whole.validation.size());
  auto frames_trained = torch::tensor({train_frames.size(0)}, torch::kFloat32);
  if (group != nullptr) group->start_all_reduce_sum(frames_trained)();
  report.train_frames = static_cast<int64_t>(frames_trained.item<double>());
  report.autoencoder_steps = autoencoder_step;
  report.steps = step;
  if (!rank_zero) return model;  // rank 0 alone evaluates and reports
  report.quality = evaluate();
  {
    c10::InferenceMode guard;
    const auto held = torch::tensor(demo_frames(frames, validation_demos), kLong);
    const auto index = held.narrow(0, 0, std::min<int64_t>(256, held.size(0)));
    report.reconstruction_psnr.clear();
    for (int64_t k = 0; k < model_options.streams(); ++k) {
      auto& autoencoder = model->autoencoder(k);
      const auto images = frames.images[k].index_select(0, index);
      report.reconstruction_psnr.push_back(mean_psnr(autoencoder->decode(autoencoder->encode(images)), images));
    }
  }
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  if (progress) progress({"done", step, options.steps, report.loss, &report.quality});
  return model;
}

}  // namespace qwm
