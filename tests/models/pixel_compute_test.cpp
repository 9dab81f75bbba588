// How the pixel networks compute (ConvCompute: compute.dtype, compute.channels_last;
// docs/performance.md, "Pixel networks: channels-last and bfloat16"), on known inputs:
//
// - channels-last float32 is the pixel encoder's float32 path of before, bit for bit (its input,
//   permuted from HWC, was already channels-last), and within 1e-5 of the NCHW layout elsewhere;
//   the video world model's U-Net stays NCHW in either layout;
// - bfloat16 stays within stated bounds of float32 (forward: 2 % relative; gradients: 10 %, the
//   encoder's conv biases 20 %);
// - parameters and gradients stay float32, so a checkpoint trained in one mode loads in the other
//   and gives the other mode's numbers; the compute is never written to a checkpoint.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include <filesystem>
#include <string>

#include "models/checkpoint.h"
#include "models/frame_autoencoder.h"
#include "models/module_utils.h"
#include "models/pixel_encoder.h"
#include "models/video_world_model.h"

namespace qwm::models {
namespace {

const ConvCompute kChannelsLast{torch::kFloat32, true};
const ConvCompute kContiguous{torch::kFloat32, false};
const ConvCompute kBfloat16{torch::kBFloat16, true};
const ConvCompute kBfloat16Contiguous{torch::kBFloat16, false};

double relative_error(const torch::Tensor& value, const torch::Tensor& reference) {
  return ((value.to(torch::kFloat64) - reference.to(torch::kFloat64)).norm() / reference.to(torch::kFloat64).norm())
      .item<double>();
}

double max_difference(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.to(torch::kFloat64) - b.to(torch::kFloat64)).abs().max().item<double>();
}

torch::Tensor random_images(int64_t batch, int64_t size, int64_t channels) {
  return torch::randint(0, 256, {batch, size, size, channels}, torch::TensorOptions().dtype(torch::kUInt8));
}

PixelEncoder small_encoder() {
  PixelEncoderOptions o;
  o.image_size = 32;
  o.conv_channels = 16;
  o.feature_dim = 20;
  torch::manual_seed(0);
  PixelEncoder encoder(o);
  encoder->eval();  // no augmentation: every mode sees the same pixels
  return encoder;
}

// d (sum of features * fixed weights) / d parameter, for every parameter, in `compute`.
std::vector<torch::Tensor> encoder_gradients(PixelEncoder& encoder, const torch::Tensor& images,
                                             const ConvCompute& compute) {
  encoder->set_compute(compute);
  encoder->zero_grad();
  const auto features = encoder->forward(images);
  const auto weights = torch::linspace(-1, 1, features.numel()).view(features.sizes());
  (features * weights).sum().backward();
  std::vector<torch::Tensor> gradients;
  for (const auto& p : encoder->parameters()) gradients.push_back(p.grad().clone());
  return gradients;
}

TEST(PixelCompute, ChannelsLastIsTheEncodersFloat32PathOfBeforeBitForBit) {
  auto encoder = small_encoder();
  EXPECT_TRUE(encoder->compute().channels_last);  // the default
  EXPECT_EQ(encoder->compute().dtype, torch::kFloat32);
  torch::manual_seed(1);
  const auto images = random_images(8, 32, 3);
  // The trunk as it was written before ConvCompute: the permuted input, conv->forward.
  torch::Tensor before = images.permute({0, 3, 1, 2}).to(torch::kFloat32).div(255.0).sub(0.5);
  for (auto conv : encoder->convs()) before = torch::relu(conv->forward(before));
  EXPECT_TRUE(torch::equal(encoder->conv_features(images), before));
}

TEST(PixelCompute, ChannelsLastAndContiguousAgreeInFloat32) {
  auto encoder = small_encoder();
  torch::manual_seed(1);
  const auto images = random_images(8, 32, 3);
  const auto last = encoder->forward(images);
  encoder->set_compute(kContiguous);
  const auto contiguous = encoder->forward(images);
  EXPECT_LT(max_difference(last, contiguous), 1e-5);
  EXPECT_TRUE(encoder->conv_features(images).is_contiguous());
  encoder->set_compute(kChannelsLast);
  EXPECT_TRUE(encoder->conv_features(images).is_contiguous(at::MemoryFormat::ChannelsLast));
}

TEST(PixelCompute, Bfloat16EncoderStaysWithinBoundsOfFloat32) {
  auto encoder = small_encoder();
  torch::manual_seed(1);
  const auto images = random_images(8, 32, 3);
  const auto reference = encoder->forward(images);
  const auto reference_trunk = encoder->conv_features(images);
  const auto reference_gradients = encoder_gradients(encoder, images, kChannelsLast);
  for (const auto& compute : {kBfloat16, kBfloat16Contiguous}) {
    encoder->set_compute(compute);
    const auto features = encoder->forward(images);
    EXPECT_EQ(features.scalar_type(), torch::kFloat32);
    EXPECT_EQ(encoder->conv_features(images).scalar_type(), torch::kFloat32);
    EXPECT_LT(relative_error(features, reference), 0.02);
    EXPECT_LT(relative_error(encoder->conv_features(images), reference_trunk), 0.02);
    const auto gradients = encoder_gradients(encoder, images, compute);
    const auto parameters = encoder->parameters();
    for (size_t i = 0; i < gradients.size(); ++i) {
      EXPECT_EQ(parameters[i].scalar_type(), torch::kFloat32);
      EXPECT_EQ(gradients[i].scalar_type(), torch::kFloat32);
      // Measured: conv weights 5 % to 9 %, conv biases 5 % to 12.4 % (a bias gradient sums B x H x W
      // bf16 output gradients of both signs), the Linear and LayerNorm about 1 %.
      const double bound = parameters[i].dim() > 1 ? 0.10 : 0.20;
      EXPECT_LT(relative_error(gradients[i], reference_gradients[i]), bound) << "parameter " << i;
    }
  }
}

TEST(PixelCompute, MultiCameraEncoderSetsEveryCamera) {
  MultiCameraEncoderOptions o;
  o.encoder.image_size = 32;
  MultiCameraEncoder encoder(o);
  encoder->set_compute(kBfloat16);
  for (size_t k = 0; k < o.cameras.size(); ++k) EXPECT_EQ(encoder->camera(k)->compute().dtype, torch::kBFloat16);
  auto copy = deep_copy(encoder);  // a copy computes as its original
  EXPECT_EQ(copy->camera(1)->compute().dtype, torch::kBFloat16);
  PixelObservation obs;
  for (size_t k = 0; k < o.cameras.size(); ++k) obs.images.push_back(random_images(2, 32, 3));
  EXPECT_EQ(encoder->forward(obs).scalar_type(), torch::kFloat32);
}

// A few Adam steps of the encoder in one mode, a save, a load into a fresh encoder in the other
// mode: the same float32 parameters, and the features the other mode gives for them.
TEST(PixelCompute, CheckpointTrainedInOneModeLoadsInTheOther) {
  const auto path = (std::filesystem::temp_directory_path() / "qwm_pixel_compute_encoder.pt").string();
  torch::manual_seed(2);
  const auto images = random_images(8, 32, 3);
  for (const auto& [trained, loaded] : {std::pair{kBfloat16, kChannelsLast}, std::pair{kChannelsLast, kBfloat16}}) {
    auto encoder = small_encoder();
    encoder->set_compute(trained);
    encoder->train();
    torch::optim::Adam adam(encoder->parameters(), torch::optim::AdamOptions(1e-3));
    for (int step = 0; step < 3; ++step) {
      adam.zero_grad();
      encoder->forward(images).pow(2).mean().backward();
      adam.step();
    }
    encoder->eval();
    torch::save(encoder, path);
    auto fresh = small_encoder();
    fresh->set_compute(loaded);
    torch::load(fresh, path);
    EXPECT_EQ(fresh->compute().dtype, loaded.dtype);  // the file holds no compute
    const auto saved = encoder->parameters(), read = fresh->parameters();
    for (size_t i = 0; i < saved.size(); ++i) {
      EXPECT_EQ(read[i].scalar_type(), torch::kFloat32);
      EXPECT_TRUE(torch::equal(read[i], saved[i])) << "parameter " << i;
    }
    encoder->set_compute(loaded);
    EXPECT_TRUE(torch::equal(fresh->forward(images), encoder->forward(images)));
  }
  std::filesystem::remove(path);
}

FrameAutoencoder small_autoencoder() {
  FrameAutoencoderOptions o;
  o.image_size = 32;
  o.width = 16;
  torch::manual_seed(3);
  return FrameAutoencoder(o);
}

TEST(PixelCompute, FrameAutoencoderAgreesAcrossLayoutsAndBfloat16StaysWithinBounds) {
  auto autoencoder = small_autoencoder();
  torch::manual_seed(4);
  const auto images = random_images(4, 32, 3);
  EXPECT_TRUE(autoencoder->compute().channels_last);
  const auto latents = autoencoder->encode(images);
  const auto decoded = autoencoder->decode(latents);
  const auto loss = autoencoder->reconstruction_loss(images);
  loss.backward();
  std::vector<torch::Tensor> reference_gradients;
  for (const auto& p : autoencoder->parameters()) reference_gradients.push_back(p.grad().clone());

  autoencoder->set_compute(kContiguous);
  EXPECT_LT(max_difference(autoencoder->encode(images), latents), 1e-5);
  EXPECT_LT(max_difference(autoencoder->decode(latents), decoded), 1e-3);  // on the [0, 255] scale

  autoencoder->set_compute(kBfloat16);
  const auto low_latents = autoencoder->encode(images);
  const auto low_decoded = autoencoder->decode(latents);
  EXPECT_EQ(low_latents.scalar_type(), torch::kFloat32);
  EXPECT_EQ(low_decoded.scalar_type(), torch::kFloat32);
  EXPECT_LT(relative_error(low_latents, latents), 0.02);
  EXPECT_LT(relative_error(low_decoded, decoded), 0.02);
  autoencoder->zero_grad();
  const auto low_loss = autoencoder->reconstruction_loss(images);
  EXPECT_NEAR(low_loss.item<double>(), loss.item<double>(), 0.02 * loss.item<double>());
  low_loss.backward();
  const auto parameters = autoencoder->parameters();
  for (size_t i = 0; i < parameters.size(); ++i) {
    EXPECT_EQ(parameters[i].grad().scalar_type(), torch::kFloat32);
    EXPECT_LT(relative_error(parameters[i].grad(), reference_gradients[i]), 0.10) << "parameter " << i;
  }
}

VideoWorldModelOptions small_world_model_options() {
  VideoWorldModelOptions o;
  o.autoencoder.image_size = 32;
  o.autoencoder.width = 8;
  o.width = 16;
  o.condition_dim = 32;
  o.action_hidden = 32;
  o.proprio_dim = 3;
  o.groups = 4;
  return o;
}

struct WorldModelInputs {
  VideoState state, next;
  torch::Tensor actions;
};

WorldModelInputs world_model_inputs(VideoWorldModel& model) {
  torch::manual_seed(5);
  const int64_t batch = 6, c = model->options().latent_channels(), h = model->options().latent_size();
  WorldModelInputs in;
  in.state.latents = torch::randn({batch, c, h, h});
  in.state.proprio = torch::randn({batch, 3});
  in.next.latents = in.state.latents + 0.3 * torch::randn({batch, c, h, h});
  in.next.proprio = in.state.proprio + 0.1;
  in.actions = torch::randn({batch, 7});
  return in;
}

// The loss and its gradients on fixed noise (the model's generator seeded the same each time).
struct WorldModelRun {
  torch::Tensor loss, clean;
  std::vector<torch::Tensor> gradients;
};

WorldModelRun world_model_run(VideoWorldModel& model, const WorldModelInputs& in, const ConvCompute& compute) {
  model->set_compute(compute);
  model->zero_grad();
  auto generator = at::detail::createCPUGenerator(7);
  const auto loss = model->loss(in.state, in.actions, in.next, generator);
  loss.total.backward();
  WorldModelRun run{loss.total.detach(), loss.prediction.latents, {}};
  for (const auto& p : model->dynamics_parameters())
    run.gradients.push_back(p.grad().defined() ? p.grad().clone() : torch::zeros_like(p));
  return run;
}

TEST(PixelCompute, VideoWorldModelAgreesAcrossLayoutsAndBfloat16StaysWithinBounds) {
  torch::manual_seed(6);
  VideoWorldModel model(small_world_model_options());
  {  // a trained model's last conv is not zero: give it weights so that the prediction moves
    torch::NoGradGuard no_grad;
    for (auto& p : model->dynamics_parameters()) p.copy_(torch::randn_like(p) * 0.1);
  }
  const auto in = world_model_inputs(model);
  EXPECT_TRUE(model->options().compute.channels_last);
  const auto reference = world_model_run(model, in, kChannelsLast);
  // The U-Net stays NCHW in either layout (faster at the latent grid): the same numbers.
  const auto contiguous = world_model_run(model, in, kContiguous);
  EXPECT_TRUE(torch::equal(contiguous.clean, reference.clean));
  EXPECT_TRUE(torch::equal(contiguous.loss, reference.loss));
  for (size_t i = 0; i < reference.gradients.size(); ++i)
    EXPECT_TRUE(torch::equal(contiguous.gradients[i], reference.gradients[i])) << "parameter " << i;

  const auto low = world_model_run(model, in, kBfloat16);
  EXPECT_EQ(low.clean.scalar_type(), torch::kFloat32);
  EXPECT_LT(relative_error(low.clean, reference.clean), 0.02);
  EXPECT_NEAR(low.loss.item<double>(), reference.loss.item<double>(), 0.02 * reference.loss.item<double>());
  for (size_t i = 0; i < reference.gradients.size(); ++i) {
    EXPECT_EQ(low.gradients[i].scalar_type(), torch::kFloat32);
    EXPECT_LT(relative_error(low.gradients[i], reference.gradients[i]), 0.10) << "parameter " << i;
  }
  // Sampling (no graph) in bf16: float32 latents near float32's.
  torch::NoGradGuard no_grad;
  const auto sampled = model->sample_next(in.state, in.actions, 2, at::detail::createCPUGenerator(8));
  model->set_compute(kChannelsLast);
  const auto sampled_reference = model->sample_next(in.state, in.actions, 2, at::detail::createCPUGenerator(8));
  EXPECT_EQ(sampled.latents.scalar_type(), torch::kFloat32);
  EXPECT_LT(relative_error(sampled.latents, sampled_reference.latents), 0.02);
}

TEST(PixelCompute, VideoWorldModelComputeIsNeitherSavedNorRead) {
  auto options = small_world_model_options();
  options.compute = kBfloat16;
  VideoWorldModel model(options);
  EXPECT_EQ(model->autoencoder(1)->compute().dtype, torch::kBFloat16);  // the constructor hands it down
  EXPECT_FALSE(nlohmann::json(options).contains("compute"));
  const auto path = (std::filesystem::temp_directory_path() / "qwm_pixel_compute_vwm.pt").string();
  save_model(model, path);
  auto loaded = load_video_world_model(path);
  EXPECT_EQ(loaded->options().compute.dtype, torch::kFloat32);  // the default, whatever trained it
  const auto saved = model->parameters(), read = loaded->parameters();
  ASSERT_EQ(saved.size(), read.size());
  for (size_t i = 0; i < saved.size(); ++i) EXPECT_TRUE(torch::equal(saved[i], read[i]));
  loaded->set_compute(kBfloat16);
  EXPECT_EQ(loaded->autoencoder(0)->compute().dtype, torch::kBFloat16);
  std::filesystem::remove(path);
}

TEST(PixelCompute, OnlyFloat32AndBfloat16) {
  EXPECT_THROW((ConvCompute{torch::kFloat16, true}.validate()), std::invalid_argument);
  auto encoder = small_encoder();
  EXPECT_THROW(encoder->set_compute(ConvCompute{torch::kFloat64, true}), std::invalid_argument);
  encoder->to(torch::kFloat64);
  EXPECT_THROW(encoder->set_compute(kBfloat16), std::invalid_argument);  // bf16 needs float32 masters
}

}  // namespace
}  // namespace qwm::models
