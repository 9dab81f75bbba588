// The DrQ-v2 pixel encoder: output shapes, random-shift augmentation (range, identity, eval off),
// the instruction embedding, and where the critic's gradient goes.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <ATen/CPUGeneratorImpl.h>
#include <nlohmann/json.hpp>

#include "models/module_utils.h"
#include "models/pixel_encoder.h"

namespace qwm::models {
namespace {

torch::Tensor random_images(int64_t batch, int64_t size, int64_t channels) {
  return torch::randint(0, 256, {batch, size, size, channels}, torch::TensorOptions().dtype(torch::kUInt8));
}

MultiCameraEncoderOptions multi_options(std::vector<std::string> cameras, int64_t size, int64_t frame_stack,
                                        int64_t proprio = 9, int64_t vocab = 20) {
  MultiCameraEncoderOptions o;
  o.cameras = std::move(cameras);
  o.encoder.image_size = size;
  o.encoder.frame_stack = frame_stack;
  o.proprio_dim = proprio;
  o.vocab_size = vocab;
  return o;
}

PixelObservation random_observation(const MultiCameraEncoderOptions& o, int64_t batch) {
  PixelObservation obs;
  for (size_t k = 0; k < o.cameras.size(); ++k)
    obs.images.push_back(random_images(batch, o.encoder.image_size, o.encoder.input_channels()));
  if (o.proprio_dim > 0) obs.proprio = torch::randn({batch, o.proprio_dim});
  if (o.vocab_size > 0) obs.tokens = torch::randint(0, o.vocab_size, {batch, 6}, torch::kLong);
  return obs;
}

TEST(PixelEncoder, OutputShapesForOneAndTwoCamerasWithAndWithoutFrameStacking) {
  torch::manual_seed(0);
  for (int64_t size : {64, 128}) {
    for (int64_t stack : {1, 3}) {
      const std::string where = std::to_string(size) + " px, stack " + std::to_string(stack);
      // Two cameras (each camera's encoder is also checked alone).
      const auto options = multi_options({"agentview_rgb", "eye_in_hand_rgb"}, size, stack);
      EXPECT_EQ(options.encoder.conv_output_size(), size == 64 ? 25 : 57);
      MultiCameraEncoder multi(options);
      EXPECT_EQ(multi->feature_dim(), 2 * 50 + 9 + 16);
      const auto out = multi->forward(random_observation(options, 3));
      EXPECT_EQ(out.sizes(), (std::vector<int64_t>{3, 2 * 50 + 9 + 16})) << where;
      const auto features = multi->camera(1)->forward(random_images(2, size, 3 * stack));
      EXPECT_EQ(features.sizes(), (std::vector<int64_t>{2, 50})) << where;
      EXPECT_LE(features.abs().max().item<float>(), 1.f);  // tanh
      EXPECT_EQ(multi->camera(1)->conv_features(random_images(1, size, 3 * stack)).sizes(),
                (std::vector<int64_t>{1, 32, size == 64 ? 25 : 57, size == 64 ? 25 : 57}));
      EXPECT_THROW(multi->camera(0)->forward(random_images(2, size, 3 * stack + 1)), std::invalid_argument);
      if (size == 64) {  // one camera
        const auto one = multi_options({"agentview_rgb"}, size, stack);
        MultiCameraEncoder single(one);
        EXPECT_EQ(single->forward(random_observation(one, 3)).sizes(), (std::vector<int64_t>{3, 50 + 9 + 16})) << where;
      }
    }
  }
  // No proprio, no instruction: cameras * 50.
  const auto bare = multi_options({"a", "b"}, 64, 1, 0, 0);
  MultiCameraEncoder encoder(bare);
  EXPECT_EQ(encoder->forward(random_observation(bare, 2)).sizes(), (std::vector<int64_t>{2, 100}));
}

TEST(PixelEncoder, OptionsValidateAndRoundTripThroughJson) {
  PixelEncoderOptions small;
  small.image_size = 15;  // 7 -> 5 -> 3 -> 1
  EXPECT_NO_THROW(small.validate());
  EXPECT_EQ(small.conv_output_size(), 1);
  small.image_size = 14;
  try {
    small.validate();
    FAIL() << "image_size 14 should be too small for 4 layers";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("PixelEncoderOptions.image_size"), std::string::npos) << e.what();
  }
  MultiCameraEncoderOptions o = multi_options({"agentview_rgb", "eye_in_hand_rgb"}, 128, 2, 7, 30);
  o.encoder.shift_pad = 8;
  const nlohmann::json json = o;
  const MultiCameraEncoderOptions back = json.get<MultiCameraEncoderOptions>();
  EXPECT_EQ(back.cameras, o.cameras);
  EXPECT_EQ(back.encoder.image_size, 128);
  EXPECT_EQ(back.encoder.frame_stack, 2);
  EXPECT_EQ(back.encoder.shift_pad, 8);
  EXPECT_EQ(back.feature_dim(), o.feature_dim());
  EXPECT_THROW(nlohmann::json({{"camras", {"a"}}}).get<MultiCameraEncoderOptions>(), std::invalid_argument);
  MultiCameraEncoderOptions twice = o;
  twice.cameras = {"a", "a"};
  EXPECT_THROW(twice.validate(), std::invalid_argument);
}

TEST(RandomShift, MovesASingleBrightPixelByAtMostPadInEachAxis) {
  const int64_t batch = 256, size = 32, pad = 4;
  auto images = torch::zeros({batch, size, size, 3}, torch::kUInt8);
  images.select(1, 14).select(1, 17).fill_(255);  // pixel (y 14, x 17), every channel
  auto generator = at::make_generator<at::CPUGeneratorImpl>(5);
  const auto shifted = random_shift(images, pad, generator);
  ASSERT_EQ(shifted.sizes(), images.sizes());
  ASSERT_EQ(shifted.scalar_type(), torch::kUInt8);
  // Exactly one bright pixel per image (it is far from the border), all channels alike.
  const auto bright = shifted.select(3, 0).eq(255).reshape({batch, -1});
  EXPECT_TRUE(torch::equal(bright.sum(1), torch::ones({batch}, torch::kLong)));
  const auto position = bright.to(torch::kInt).argmax(1);
  const auto dy = (position.div(size, "floor") - 14).abs(), dx = (position.remainder(size) - 17).abs();
  EXPECT_LE(dy.max().item<int64_t>(), pad);
  EXPECT_LE(dx.max().item<int64_t>(), pad);
  // Independent shifts per image: every offset in [-4, 4] shows up over 256 images.
  EXPECT_EQ(std::get<0>(torch::_unique(position.div(size, "floor"))).numel(), 2 * pad + 1);
  EXPECT_EQ(std::get<0>(torch::_unique(position.remainder(size))).numel(), 2 * pad + 1);
  // The same seed gives the same shifts.
  auto again = at::make_generator<at::CPUGeneratorImpl>(5);
  EXPECT_TRUE(torch::equal(random_shift(images, pad, again), shifted));
}

TEST(RandomShift, EqualsReplicatePadThenCropAndIsTheIdentityWithPadZero) {
  torch::manual_seed(3);
  const int64_t batch = 5, size = 12, pad = 4;
  const auto images = random_images(batch, size, 3);
  const auto shifts = torch::tensor({-4, 4, 0, 0, 3, -2, -1, -4, 4, 4}, torch::kLong).reshape({batch, 2});
  const auto shifted = shift_images(images, shifts);
  namespace F = torch::nn::functional;
  const auto padded = F::pad(images.permute({0, 3, 1, 2}).to(torch::kFloat32),
                             F::PadFuncOptions({pad, pad, pad, pad}).mode(torch::kReplicate));
  for (int64_t b = 0; b < batch; ++b) {
    const int64_t dy = shifts[b][0].item<int64_t>(), dx = shifts[b][1].item<int64_t>();
    const auto crop = padded[b].narrow(1, pad + dy, size).narrow(2, pad + dx, size).permute({1, 2, 0});
    EXPECT_TRUE(torch::equal(shifted[b], crop.to(torch::kUInt8))) << "image " << b;
  }
  EXPECT_TRUE(torch::equal(random_shift(images, 0), images));
  EXPECT_TRUE(torch::equal(shift_images(images, torch::zeros({batch, 2}, torch::kLong)), images));
  // Float images shift the same way.
  EXPECT_TRUE(torch::equal(shift_images(images.to(torch::kFloat32), shifts), shifted.to(torch::kFloat32)));
  EXPECT_THROW(random_shift(images, -1), std::invalid_argument);
}

TEST(PixelEncoder, AugmentsInTrainModeOnlyNeverInEval) {
  torch::manual_seed(4);
  PixelEncoderOptions options;
  options.image_size = 32;
  PixelEncoder encoder(options);
  PixelEncoderOptions plain_options = options;
  plain_options.augment = false;
  PixelEncoder plain(plain_options);
  {
    torch::NoGradGuard no_grad;
    for (size_t i = 0; i < encoder->parameters().size(); ++i) plain->parameters()[i].copy_(encoder->parameters()[i]);
  }
  const auto images = random_images(8, 32, 3);
  const auto reference = plain->forward(images);  // train() mode but augment = false
  auto generator = at::make_generator<at::CPUGeneratorImpl>(9);
  ASSERT_TRUE(encoder->is_training());
  const auto augmented = encoder->forward(images, false, generator);
  EXPECT_FALSE(torch::allclose(augmented, reference));
  // Same generator seed, same augmentation.
  auto replay = at::make_generator<at::CPUGeneratorImpl>(9);
  EXPECT_TRUE(torch::allclose(encoder->forward(images, false, replay), augmented));

  encoder->eval();
  EXPECT_TRUE(torch::allclose(encoder->forward(images, false, generator), reference));
  EXPECT_TRUE(torch::allclose(encoder->forward(images), reference));

  // The multi-camera module passes eval() down to every camera.
  const auto multi_opts = multi_options({"a", "b"}, 32, 1);
  MultiCameraEncoder multi(multi_opts);
  const auto obs = random_observation(multi_opts, 4);
  multi->eval();
  EXPECT_TRUE(torch::equal(multi->forward(obs), multi->forward(obs)));
  multi->train();
  EXPECT_FALSE(torch::equal(multi->forward(obs), multi->forward(obs)));
}

TEST(PixelEncoder, InstructionEmbeddingIsTheMaskedMeanOfTheTokens) {
  torch::manual_seed(6);
  MultiCameraEncoder encoder(multi_options({"a"}, 16, 1, 0, 10));
  const auto tokens = torch::tensor({3, 5, 0, 0, 0, 0, 0, 0, 7, 0, 0, 7}, torch::kLong).reshape({3, 4});
  const auto embedded = encoder->embed_instruction(tokens);
  const auto table = encoder->instruction_embedding()->weight;
  EXPECT_TRUE(torch::allclose(embedded[0], (table[3] + table[5]) / 2));
  EXPECT_TRUE(torch::allclose(embedded[1], torch::zeros({16})));
  EXPECT_TRUE(torch::allclose(embedded[2], table[7]));
  EXPECT_THROW(encoder->embed_instruction(torch::tensor({{1, 10}}, torch::kLong)), std::invalid_argument);
}

TEST(PixelEncoder, CriticGradientReachesTheConvsAndDetachStopsIt) {
  torch::manual_seed(7);
  const auto options = multi_options({"agentview_rgb", "eye_in_hand_rgb"}, 32, 1, 4, 12);
  MultiCameraEncoder encoder(options);
  torch::nn::Linear critic(options.feature_dim() + 2, 1), actor(options.feature_dim(), 2);
  const auto obs = random_observation(options, 6);
  const auto action = torch::randn({6, 2});

  // Critic loss: the gradient reaches every camera's convs, the Linear and the embedding.
  const auto features = encoder->forward(obs);
  const auto q = critic->forward(torch::cat({features, action}, 1));
  (q - 1.0).square().mean().backward();
  for (size_t k = 0; k < 2; ++k)
    for (const auto& conv : encoder->camera(k)->convs()) {
      ASSERT_TRUE(conv->weight.grad().defined());
      EXPECT_GT(conv->weight.grad().abs().sum().item<float>(), 0.f);
    }
  EXPECT_GT(encoder->instruction_embedding()->weight.grad().abs().sum().item<float>(), 0.f);

  // Actor loss on detached features: nothing reaches the encoder.
  for (auto& p : encoder->parameters()) p.mutable_grad() = torch::Tensor();
  for (const bool use_flag : {true, false}) {
    const auto actor_features = use_flag ? encoder->forward(obs, /*detach=*/true) : encoder->forward(obs).detach();
    EXPECT_FALSE(actor_features.requires_grad());
    const auto a = torch::tanh(actor->forward(actor_features));
    (-critic->forward(torch::cat({actor_features, a}, 1))).mean().backward();
    for (const auto& p : encoder->parameters()) EXPECT_FALSE(p.grad().defined());
    EXPECT_TRUE(actor->weight.grad().defined());
  }
}

TEST(PixelEncoder, DeepCopyHasItsOwnWeightsAndTheSameOutput) {
  torch::manual_seed(8);
  const auto options = multi_options({"a", "b"}, 16, 2);
  MultiCameraEncoder encoder(options);
  encoder->eval();
  MultiCameraEncoder copy = deep_copy(encoder);
  const auto obs = random_observation(options, 3);
  EXPECT_TRUE(torch::allclose(copy->forward(obs), encoder->forward(obs)));
  EXPECT_NE(copy->parameters()[0].data_ptr(), encoder->parameters()[0].data_ptr());
  EXPECT_EQ(copy->named_parameters().size(), encoder->named_parameters().size());
  EXPECT_NE(encoder->named_parameters().find("camera_b.conv0.weight"), nullptr);
}

}  // namespace
}  // namespace qwm::models

