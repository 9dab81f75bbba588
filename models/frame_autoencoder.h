#pragma once
// The latent space of the video world model (docs/models.md, "Video world model"): a small
// convolutional autoencoder for one camera stream, pretrained on demonstration frames by
// reconstruction and then frozen, as the paper freezes Wan2.2's VAE.
//
//   encoder: `downsamples` x [conv 4x4 stride 2, SiLU, conv 3x3, SiLU] (the first from RGB to
//            width), conv 1x1 -> latent_channels
//   decoder: conv 3x3 (latent_channels -> width), SiLU, `downsamples - 1` x [nearest x2,
//            conv 3x3, SiLU, conv 3x3, SiLU], nearest x2, conv 3x3 -> RGB, sigmoid
//   (nothing of width `width` runs at full resolution, where a layer costs 4x the next one)
//
// Images are uint8 [B, H, W, 3] (HWC, as the renderer and the replay hold them; a float input is
// read as values in [0, 255]). encode() returns latents [B, latent_channels, h, h] with
// h = H / 2^downsamples, standardised per channel by statistics held in buffers
// (set_latent_statistics), so that the world model's noise has the latents' scale; decode()
// undoes the standardisation and returns float images [B, H, W, 3] in [0, 255].
//
// Compute (models/module_utils.h ConvCompute, set_compute; docs/performance.md "Pixel networks:
// channels-last and bfloat16"): channels-last by default; in bfloat16 only the convolutions see
// bf16 (SiLU, upsampling, sigmoid and the standardisation run in float32: LibTorch 1.13's bf16
// SiLU is 3x to 8x slower than its float32 one here). Latents and images are float32 in every mode.
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/pimpl.h>

#include <cstdint>

#include "models/module_utils.h"

namespace qwm::models {

struct FrameAutoencoderOptions {
  int64_t image_size = 64;      // H = W, divisible by 2^downsamples
  int64_t width = 32;           // conv channels
  int64_t downsamples = 2;      // latent side = image_size / 2^downsamples (64 px -> 16)
  int64_t latent_channels = 4;  // 64 px, 2 downsamples, 4 channels: 1,024 latents for 12,288 pixel values

  void validate() const;
  int64_t latent_size() const { return image_size >> downsamples; }
};
void to_json(nlohmann::json& json, const FrameAutoencoderOptions& options);
void from_json(const nlohmann::json& json, FrameAutoencoderOptions& options);

class FrameAutoencoderImpl : public torch::nn::Cloneable<FrameAutoencoderImpl> {
 public:
  static constexpr const char* kKind = "FrameAutoencoder";

  explicit FrameAutoencoderImpl(FrameAutoencoderOptions options);
  void reset() override;

  // images [B, H, W, 3] -> standardised latents [B, latent_channels, h, h].
  torch::Tensor encode(const torch::Tensor& images);
  // standardised latents [B, latent_channels, h, h] -> float images [B, H, W, 3] in [0, 255].
  torch::Tensor decode(const torch::Tensor& latents);
  // Mean squared reconstruction error of images [B, H, W, 3] on the [0, 1] scale.
  torch::Tensor reconstruction_loss(const torch::Tensor& images);
  // Sets the standardisation from the raw latents of `images` (per channel mean and std, the std
  // floored at 1e-3); call once after training, before the world model is fit.
  void set_latent_statistics(const torch::Tensor& images);

  // How the convolutions run (not saved: a checkpoint loads in either mode).
  void set_compute(const ConvCompute& compute);
  const ConvCompute& compute() const { return compute_; }

  const FrameAutoencoderOptions& options() const { return options_; }
  torch::Tensor latent_mean() const { return latent_mean_; }
  torch::Tensor latent_std() const { return latent_std_; }

 private:
  torch::Tensor check_images(const torch::Tensor& images) const;  // -> float [B, 3, H, W] in [0, 1]
  torch::Tensor raw_latents(const torch::Tensor& images);
  torch::Tensor run(torch::nn::Sequential& layers, torch::Tensor x);  // -> float32

  FrameAutoencoderOptions options_;
  ConvCompute compute_;
  torch::nn::Sequential encoder_{nullptr}, decoder_{nullptr};
  torch::Tensor latent_mean_, latent_std_;  // buffers [latent_channels]
};
TORCH_MODULE(FrameAutoencoder);

}  // namespace qwm::models
