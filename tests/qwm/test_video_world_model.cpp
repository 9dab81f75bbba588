// The video world model on a synthetic video whose answer is known: a white square that the
// action moves. After training (autoencoders, then the denoiser), one Euler step predicts the
// moved square and beats copying the frame; K samples differ; training is reproducible and
// resumable; checkpoints round-trip; bad inputs are one-line errors.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <ATen/CPUGeneratorImpl.h>

#include <algorithm>
#include <filesystem>
#include <random>

#include "models/checkpoint.h"
#include "models/video_world_model.h"
#include "on_ranks.h"
#include "qwm/video_quality.h"
#include "qwm/video_world_model_training.h"

namespace qwm {
namespace {

constexpr int64_t kSize = 16, kSquare = 4, kMove = 2;  // pixels; the action moves the square 2 px per unit

// The square's top-left corner at (x, y); stream 1 sees the scene mirrored left to right.
torch::Tensor square_image(int64_t x, int64_t y, bool mirrored) {
  auto image = torch::zeros({kSize, kSize, 3}, torch::kUInt8);
  const int64_t left = mirrored ? kSize - kSquare - x : x;
  image.narrow(0, y, kSquare).narrow(1, left, kSquare).fill_(255);
  return image;
}

int64_t moved(int64_t position, int64_t direction) {
  return std::clamp<int64_t>(position + kMove * direction, 0, kSize - kSquare);
}

// `count` demos of `length` frames, random actions in {-1, 0, 1}^2 (7-D, the rest 0).
std::vector<PixelDemo> square_demos(int count, int length, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int64_t> position(0, kSize - kSquare), direction(-1, 1);
  std::vector<PixelDemo> demos;
  for (int d = 0; d < count; ++d) {
    int64_t x = position(rng), y = position(rng);
    std::vector<torch::Tensor> left, right, proprio, actions;
    for (int t = 0; t < length; ++t) {
      left.push_back(square_image(x, y, false));
      right.push_back(square_image(x, y, true));
      proprio.push_back(torch::tensor({float(x) / kSize, float(y) / kSize}));
      const int64_t dx = direction(rng), dy = direction(rng);
      auto action = torch::zeros({7});
      action[0] = float(dx);
      action[1] = float(dy);
      actions.push_back(action);
      x = moved(x, dx);
      y = moved(y, dy);
    }
    PixelDemo demo;
    demo.images = {torch::stack(left), torch::stack(right)};
    demo.proprio = torch::stack(proprio);
    demo.actions = torch::stack(actions);
    demo.rewards = torch::zeros({length});
    demo.dones = torch::zeros({length});
    demo.name = "demo_" + std::to_string(d);
    demos.push_back(demo);
  }
  return demos;
}

VideoWorldModelTrainingOptions small_options() {
  VideoWorldModelTrainingOptions o;
  o.model.cameras = {"left", "right"};
  o.model.autoencoder.image_size = kSize;
  o.model.autoencoder.width = 16;
  o.model.autoencoder.downsamples = 1;
  o.model.autoencoder.latent_channels = 4;
  o.model.width = 16;
  o.model.groups = 4;
  o.model.condition_dim = 32;
  o.model.action_hidden = 32;
  o.model.context_noise = 0.05;
  o.autoencoder_steps = 300;
  o.steps = 600;
  o.batch = 32;
  o.autoencoder_lr = 1e-3;
  o.lr = 1e-3;
  o.validation_fraction = 0.25;
  o.horizons = {1, 2};
  o.eval_windows = 48;
  o.eval_every = 0;
  o.checkpoint_every = 0;
  return o;
}

std::string scratch(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("qwm_vwm_" + name + "_" + std::to_string(::getpid()))).string();
}

// Brightness-weighted centre (x, y) of a float image [H, W, 3].
std::pair<double, double> centroid(const torch::Tensor& image) {
  const auto weight = image.to(torch::kFloat64).mean(2);
  const auto total = weight.sum().item<double>();
  const auto columns = torch::arange(kSize, torch::kFloat64);
  return {(weight.sum(0) * columns).sum().item<double>() / total, (weight.sum(1) * columns).sum().item<double>() / total};
}

TEST(VideoQuality, PsnrAndSsimOnKnownImages) {
  const auto a = torch::randint(0, 200, {2, 16, 16, 3}, torch::TensorOptions().dtype(torch::kUInt8));
  EXPECT_DOUBLE_EQ(mean_psnr(a, a), 100.0);
  EXPECT_NEAR(mean_ssim(a, a), 1.0, 1e-9);
  // Every pixel off by 10: MSE 100, PSNR = 10 log10(255^2 / 100) = 28.13 dB.
  EXPECT_NEAR(mean_psnr(a.to(torch::kFloat32) + 10, a), 10 * std::log10(255.0 * 255.0 / 100.0), 1e-9);
  EXPECT_LT(mean_ssim(255 - a.to(torch::kFloat32), a), 0.0);  // the negative correlates negatively
  EXPECT_THROW(mean_psnr(a, a.narrow(1, 0, 8)), std::invalid_argument);
  EXPECT_THROW(mean_ssim(a.narrow(1, 0, 8).narrow(2, 0, 8), a.narrow(1, 0, 8).narrow(2, 0, 8)), std::invalid_argument);
}

TEST(VideoWorldModel, OneEulerStepPredictsTheMovedSquareAndBeatsCopyingTheFrame) {
  const auto frames = video_frames_from_demos(square_demos(16, 24, 1));
  VideoTrainingReport report;
  std::vector<std::string> stages;
  auto model = train_video_world_model(frames, small_options(), scratch("square") + "/checkpoint.pt", false, report,
                                       [&](const VideoTrainingProgress& p) {
                                         if (stages.empty() || stages.back() != p.stage) stages.push_back(p.stage);
                                       });
  std::filesystem::remove_all(scratch("square"));
  EXPECT_EQ(stages, (std::vector<std::string>{"autoencoder", "dynamics", "done"}));
  ASSERT_EQ(report.quality.streams.size(), 2u);
  for (double psnr : report.reconstruction_psnr) EXPECT_GT(psnr, 25.0);
  for (size_t k = 0; k < 2; ++k) {
    const auto& q = report.quality.streams[k];
    for (int64_t h : {1, 2}) {
      // 2 dB: the right camera's one-step PSNR beats copying by 3.5 dB under g++ and by 2.8 under
      // clang with the sanitizers (docs/reliability.md), its reconstruction capping it near 29 dB.
      EXPECT_GT(q.psnr.at(h), q.copy_psnr.at(h) + 2.0) << "stream " << k << " horizon " << h;
      EXPECT_GT(q.ssim.at(h), q.copy_ssim.at(h)) << "stream " << k << " horizon " << h;
    }
  }
  EXPECT_LT(report.quality.proprio_mse.at(1), 0.5 * report.quality.copy_proprio_mse.at(1));

  // The square at (6, 6) pushed right (+1, 0) lands at (8, 6): its centre moves from 7.5 to 9.5.
  c10::InferenceMode guard;
  models::PixelObservation obs;
  obs.images = {square_image(6, 6, false).unsqueeze(0), square_image(6, 6, true).unsqueeze(0)};
  obs.proprio = torch::tensor({{6.f / kSize, 6.f / kSize}});
  auto action = torch::zeros({1, 7});
  action[0][0] = 1;
  const auto state = model->encode(obs);
  auto generator = at::detail::createCPUGenerator(5);
  ASSERT_EQ(model->options().sampling_steps, 1);
  const auto next = model->sample_next(state, action, 1, generator);
  const auto decoded_now = model->decode(state.latents), decoded_next = model->decode(next.latents);
  const auto predicted = models::predicted_frames(obs.images[0], decoded_now[0], decoded_next[0])[0];
  const auto [x, y] = centroid(predicted);
  EXPECT_NEAR(x, 9.5, 0.75);
  EXPECT_NEAR(y, 7.5, 0.75);
  EXPECT_NEAR(next.proprio[0][0].item<double>(), 8.0 / kSize, 0.5 / kSize);

  // K samples come from K noise draws: they differ, and the same seed gives the same K.
  auto g1 = at::detail::createCPUGenerator(9), g2 = at::detail::createCPUGenerator(9);
  const auto four = model->sample_next(state, action, 4, g1), again = model->sample_next(state, action, 4, g2);
  ASSERT_EQ(four.latents.size(0), 4);
  EXPECT_TRUE(torch::equal(four.latents, again.latents));
  EXPECT_FALSE(torch::allclose(four.latents[0], four.latents[1], 0, 1e-6));
}

TEST(VideoWorldModel, TrainingIsReproducibleAndResumesExactly) {
  const auto frames = video_frames_from_demos(square_demos(4, 10, 2));
  auto options = small_options();
  options.autoencoder_steps = 12;
  options.steps = 12;
  options.clip_length = 2;  // clips unrolled on the model's own predictions
  options.checkpoint_every = 6;
  VideoTrainingReport report;
  auto whole = train_video_world_model(frames, options, scratch("whole") + "/c.pt", false, report);
  auto again = train_video_world_model(frames, options, scratch("again") + "/c.pt", false, report);
  auto cut_options = options;
  cut_options.steps = 6;
  train_video_world_model(frames, cut_options, scratch("cut") + "/c.pt", false, report);
  auto resumed = train_video_world_model(frames, options, scratch("cut") + "/c.pt", true, report);
  const auto a = whole->parameters(), b = again->parameters(), c = resumed->parameters();
  ASSERT_EQ(a.size(), c.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_TRUE(torch::equal(a[i], b[i])) << "parameter " << i << " differs between two runs of one seed";
    EXPECT_TRUE(torch::equal(a[i], c[i])) << "parameter " << i << " differs after a resume";
  }
  EXPECT_THROW(train_video_world_model(frames, options, scratch("none") + "/c.pt", true, report), std::runtime_error);
  for (const char* name : {"whole", "again", "cut"}) std::filesystem::remove_all(scratch(name));
}

// Data-parallel training (docs/distributed.md): whole demos are held out by a seeded permutation,
// the ranks share the training demos round robin, and rank 0 also holds the held-out ones.
TEST(VideoWorldModel, DemosSplitIntoHeldOutAndRankShards) {
  const auto split = split_video_demos(10, 0.2, 7);
  EXPECT_EQ(split.validation.size(), 2u);
  std::vector<int64_t> all = split.train;
  all.insert(all.end(), split.validation.begin(), split.validation.end());
  std::sort(all.begin(), all.end());
  EXPECT_EQ(all, (std::vector<int64_t>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9}));
  EXPECT_EQ(split_video_demos(10, 0.2, 7).validation, split.validation);  // the seed decides
  const auto& t = split.train;
  EXPECT_EQ(demos_of_rank(split, 0, 3), (std::vector<int64_t>{t[0], t[3], t[6], split.validation[0], split.validation[1]}));
  EXPECT_EQ(demos_of_rank(split, 2, 3), (std::vector<int64_t>{t[2], t[5]}));
  EXPECT_TRUE(split_video_demos(4, 0, 1).validation.empty());
  EXPECT_THROW(demos_of_rank(split_video_demos(3, 0.5, 1), 0, 3), std::invalid_argument);  // 2 training demos, 3 ranks
}

// 2 ranks, each training on its own shard, average their gradients: they end with the same
// weights, which training moved.
TEST(VideoWorldModel, TwoRanksOnTheirShardsEndWithTheSameWeights) {
  const auto demos = square_demos(5, 10, 3);
  auto options = small_options();
  options.autoencoder_steps = 6;
  options.steps = 6;
  options.batch = 8;
  options.clip_length = 2;
  options.eval_every = 3;      // rank 0 evaluates while rank 1 waits
  options.checkpoint_every = 4;
  options.bucket_kb = 4;       // several buckets
  const auto whole = split_video_demos(5, options.validation_fraction, options.seed + 1);
  auto model_options = options.model;  // as training makes it, from the same seed
  model_options.proprio_dim = 2;
  model_options.action_dim = 7;
  torch::manual_seed(options.seed);
  models::VideoWorldModel untrained(model_options);
  std::vector<std::vector<torch::Tensor>> weights(2);
  std::vector<VideoTrainingReport> reports(2);
  const auto errors = on_ranks(2, [&](ProcessGroup& group) {
    const int rank = group.rank();
    const auto mine = demos_of_rank(whole, rank, 2);
    std::vector<PixelDemo> held;
    for (int64_t k : mine) held.push_back(demos[static_cast<size_t>(k)]);
    VideoShard shard{&group, {}, whole};
    const int64_t training = static_cast<int64_t>(mine.size()) - (rank == 0 ? static_cast<int64_t>(whole.validation.size()) : 0);
    for (int64_t i = 0; i < static_cast<int64_t>(mine.size()); ++i) (i < training ? shard.local.train : shard.local.validation).push_back(i);
    const auto path = scratch("ranks") + "/" + std::to_string(rank) + "/c.pt";
    auto model = train_video_world_model(video_frames_from_demos(held), options, path, false, reports[static_cast<size_t>(rank)], {}, &shard);
    for (const auto& p : model->parameters()) weights[static_cast<size_t>(rank)].push_back(p.detach().clone());
    for (const auto& b : model->buffers()) weights[static_cast<size_t>(rank)].push_back(b.clone());
  });
  std::filesystem::remove_all(scratch("ranks"));
  for (const auto& e : errors) ASSERT_EQ(e, "");
  ASSERT_EQ(weights[0].size(), weights[1].size());
  for (size_t i = 0; i < weights[0].size(); ++i) EXPECT_TRUE(torch::equal(weights[0][i], weights[1][i])) << "tensor " << i;
  EXPECT_FALSE(torch::equal(weights[0][0], untrained->parameters()[0]));
  EXPECT_EQ(reports[0].train_demos, 4);
  EXPECT_EQ(reports[0].validation_demos, 1);
  EXPECT_EQ(reports[0].train_frames, 40);  // both shards' frames
  EXPECT_EQ(reports[0].quality.streams.size(), 2u);  // rank 0 scored the held-out demo
  EXPECT_TRUE(reports[1].quality.streams.empty());
}

TEST(VideoWorldModel, CheckpointRoundTripSamplesTheSame) {
  auto options = small_options().model;
  options.proprio_dim = 2;
  models::VideoWorldModel model(options);
  const auto path = scratch("model") + ".pt";
  models::save_model(model, path);
  auto loaded = models::load_video_world_model(path);
  std::filesystem::remove(path);
  c10::InferenceMode guard;
  models::PixelObservation obs;
  obs.images = {square_image(2, 3, false).unsqueeze(0), square_image(2, 3, true).unsqueeze(0)};
  obs.proprio = torch::zeros({1, 2});
  const auto state = model->encode(obs);
  auto g1 = at::detail::createCPUGenerator(3), g2 = at::detail::createCPUGenerator(3);
  const auto action = torch::ones({1, 7});
  EXPECT_TRUE(torch::equal(model->sample_next(state, action, 2, g1).latents,
                           loaded->sample_next(loaded->encode(obs), action, 2, g2).latents));
}

TEST(VideoWorldModel, ShapesAndBadInputs) {
  auto options = small_options().model;
  options.proprio_dim = 2;
  models::VideoWorldModel model(options);
  c10::InferenceMode guard;
  models::PixelObservation obs;
  obs.images = {torch::zeros({3, kSize, kSize, 3}, torch::kUInt8), torch::zeros({3, kSize, kSize, 3}, torch::kUInt8)};
  obs.proprio = torch::zeros({3, 2});
  const auto state = model->encode(obs);
  EXPECT_EQ(state.latents.sizes(), (std::vector<int64_t>{3, 8, 8, 8}));  // 2 streams x 4 channels, 16 / 2
  const auto next = model->sample_next(state, torch::zeros({3, 7}), 2);
  EXPECT_EQ(next.latents.size(0), 6);
  EXPECT_EQ(next.proprio.sizes(), (std::vector<int64_t>{6, 2}));
  EXPECT_EQ(model->decode(next.latents).at(1).sizes(), (std::vector<int64_t>{6, kSize, kSize, 3}));
  EXPECT_NO_THROW(model->sample_next(state, torch::zeros({3, 7}), 1, c10::nullopt, 4));

  auto wrong_size = obs;
  wrong_size.images[0] = torch::zeros({3, 8, 8, 3}, torch::kUInt8);
  EXPECT_THROW(model->encode(wrong_size), std::invalid_argument);
  auto one_camera = obs;
  one_camera.images.pop_back();
  EXPECT_THROW(model->encode(one_camera), std::invalid_argument);
  EXPECT_THROW(model->sample_next(state, torch::zeros({3, 6})), std::invalid_argument);
  EXPECT_THROW(model->sample_next(state, torch::zeros({3, 7}), 0), std::invalid_argument);
  EXPECT_THROW(model->sample_next(state, torch::zeros({3, 7}), 1, c10::nullopt, 5), std::invalid_argument);
  EXPECT_THROW(model->decode(torch::zeros({1, 5, 8, 8})), std::invalid_argument);
  auto odd = options;
  odd.autoencoder.image_size = 12;
  odd.autoencoder.downsamples = 2;  // latent side 3 cannot be halved
  EXPECT_THROW(models::VideoWorldModel{odd}, std::invalid_argument);
  auto steps = options;
  steps.sampling_steps = 5;
  EXPECT_THROW(steps.validate(), std::invalid_argument);

  VideoTrainingReport report;
  const auto one_demo = video_frames_from_demos(square_demos(1, 10, 3));
  EXPECT_THROW(train_video_world_model(one_demo, small_options(), scratch("bad") + "/c.pt", false, report),
               std::invalid_argument);
  const auto short_demos = video_frames_from_demos(square_demos(3, 2, 3));
  EXPECT_THROW(train_video_world_model(short_demos, small_options(), scratch("bad") + "/c.pt", false, report),
               std::invalid_argument);
}

// balance_streams: stream 0's latents change by 1 per frame, stream 1's by 2, so their mean
// squared changes are 1 and 4 and the weights (1 / change, mean 1) are 1.6 and 0.4.
TEST(VideoWorldModel, StreamBalanceWeightsAreTheInverseMeanSquaredChange) {
  const auto frame = torch::arange(3, torch::kFloat32).view({3, 1, 1, 1});
  const auto latents = torch::cat({frame, 2 * frame}, 1);  // [3 frames, 2 streams x 1 channel, 1, 1]
  const auto weights = stream_balance_weights(latents, torch::tensor({0, 1}, torch::kLong), 2);
  EXPECT_TRUE(torch::allclose(weights, torch::tensor({1.6f, 0.4f}))) << weights;
  EXPECT_THROW(stream_balance_weights(latents, torch::tensor({0}, torch::kLong), 3), std::invalid_argument);
}

// The weighted latent loss is linear in the weights, and weights of 1 give the plain loss.
TEST(VideoWorldModel, StreamWeightsScaleEachCamerasLatentError) {
  auto options = small_options().model;
  options.proprio_dim = 2;
  models::VideoWorldModel model(options);
  torch::NoGradGuard no_grad;
  const auto frames = video_frames_from_demos(square_demos(1, 5, 4));
  const auto latents = encode_frames(model, frames);
  const auto index = torch::tensor({0, 1, 2}, torch::kLong);
  const auto state = video_state_at(frames, latents, index), next = video_state_at(frames, latents, index + 1);
  const auto actions = frames.actions.index_select(0, index);
  auto latent_loss = [&](const torch::Tensor& weights) {
    auto generator = at::detail::createCPUGenerator(7);  // the same noise every call
    return model->loss(state, actions, next, generator, weights).latent.item<double>();
  };
  const double plain = latent_loss({});
  EXPECT_NEAR(latent_loss(torch::ones({2})), plain, 1e-6 * plain);
  EXPECT_NEAR(latent_loss(torch::tensor({2.0f, 0.0f})) + latent_loss(torch::tensor({0.0f, 2.0f})), 2 * plain, 1e-5 * plain);
  EXPECT_GT(std::abs(latent_loss(torch::tensor({2.0f, 0.0f})) - plain), 1e-3 * plain);  // the streams' errors differ
  EXPECT_THROW(latent_loss(torch::ones({3})), std::invalid_argument);
}

}  // namespace
}  // namespace qwm
