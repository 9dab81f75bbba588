#include "models/frame_autoencoder.h"

#include <torch/torch.h>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"

namespace qwm::models {

void FrameAutoencoderOptions::validate() const {
  detail::require_positive(image_size, "FrameAutoencoderOptions.image_size");
  detail::require_positive(width, "FrameAutoencoderOptions.width");
  detail::require_positive(latent_channels, "FrameAutoencoderOptions.latent_channels");
  if (downsamples < 0 || downsamples > 6)
    throw std::invalid_argument("FrameAutoencoderOptions.downsamples must be in [0, 6], got " + std::to_string(downsamples));
  if (image_size % (int64_t{1} << downsamples) != 0)
    throw std::invalid_argument("FrameAutoencoderOptions.image_size " + std::to_string(image_size) +
                                " is not divisible by 2^downsamples = " + std::to_string(int64_t{1} << downsamples));
}

void to_json(nlohmann::json& json, const FrameAutoencoderOptions& o) {
  json = {{"image_size", o.image_size}, {"width", o.width}, {"downsamples", o.downsamples},
          {"latent_channels", o.latent_channels}};
}

void from_json(const nlohmann::json& json, FrameAutoencoderOptions& o) {
  const std::string what = "FrameAutoencoderOptions";
  detail::check_known_keys(json, {"image_size", "width", "downsamples", "latent_channels"}, what);
  detail::read_key(json, "image_size", o.image_size, what);
  detail::read_key(json, "width", o.width, what);
  detail::read_key(json, "downsamples", o.downsamples, what);
  detail::read_key(json, "latent_channels", o.latent_channels, what);
  o.validate();
}

FrameAutoencoderImpl::FrameAutoencoderImpl(FrameAutoencoderOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void FrameAutoencoderImpl::reset() {
  namespace nn = torch::nn;
  const int64_t w = options_.width;
  auto conv = [](int64_t in, int64_t out, int64_t kernel, int64_t stride = 1) {
    return nn::Conv2d(nn::Conv2dOptions(in, out, kernel).stride(stride).padding(kernel == 4 ? 1 : kernel / 2));
  };
  // Full resolution costs the most (a 3 x 3 conv of width 32 at 64 x 64 is 38 M multiply-adds): the
  // encoder starts with its first stride-2 conv and the decoder's last upsampling goes straight to RGB.
  nn::Sequential encoder;
  for (int64_t i = 0; i < options_.downsamples; ++i) {
    encoder->push_back(conv(i == 0 ? 3 : w, w, 4, 2));
    encoder->push_back(nn::SiLU());
    encoder->push_back(conv(w, w, 3));
    encoder->push_back(nn::SiLU());
  }
  if (options_.downsamples == 0) {
    encoder->push_back(conv(3, w, 3));
    encoder->push_back(nn::SiLU());
  }
  encoder->push_back(conv(w, options_.latent_channels, 1));
  nn::Sequential decoder(conv(options_.latent_channels, w, 3), nn::SiLU());
  for (int64_t i = 0; i < options_.downsamples; ++i) {
    decoder->push_back(nn::Upsample(nn::UpsampleOptions().scale_factor(std::vector<double>{2, 2}).mode(torch::kNearest)));
    if (i + 1 == options_.downsamples) break;
    decoder->push_back(conv(w, w, 3));
    decoder->push_back(nn::SiLU());
    decoder->push_back(conv(w, w, 3));
    decoder->push_back(nn::SiLU());
  }
  decoder->push_back(conv(w, 3, 3));
  decoder->push_back(nn::Sigmoid());
  encoder_ = register_module("encoder", encoder);
  decoder_ = register_module("decoder", decoder);
  latent_mean_ = register_buffer("latent_mean", torch::zeros({options_.latent_channels}));
  latent_std_ = register_buffer("latent_std", torch::ones({options_.latent_channels}));
}

void FrameAutoencoderImpl::set_compute(const ConvCompute& compute) {
  compute.validate();
  compute_ = compute;
}

torch::Tensor FrameAutoencoderImpl::run(torch::nn::Sequential& layers, torch::Tensor x) {
  for (auto& layer : *layers) {
    if (const auto* conv = layer.ptr()->as<torch::nn::Conv2d>()) x = conv2d(*conv, x, compute_);
    else x = layer.forward(widen(x));
  }
  return widen(x);
}

torch::Tensor FrameAutoencoderImpl::check_images(const torch::Tensor& images) const {
  const int64_t s = options_.image_size;
  detail::require(images.defined() && images.dim() == 4 && images.size(1) == s && images.size(2) == s &&
                      images.size(3) == 3,
                  "FrameAutoencoder: expected images [B, " + std::to_string(s) + ", " + std::to_string(s) +
                      ", 3], got " + detail::shape_string(images));
  return images.permute({0, 3, 1, 2}).to(latent_mean_.device(), torch::kFloat32) / 255.0;
}

torch::Tensor FrameAutoencoderImpl::raw_latents(const torch::Tensor& images) {
  return run(encoder_, check_images(images));
}

torch::Tensor FrameAutoencoderImpl::encode(const torch::Tensor& images) {
  const auto shape = std::vector<int64_t>{1, options_.latent_channels, 1, 1};
  return (raw_latents(images) - latent_mean_.view(shape)) / latent_std_.view(shape);
}

torch::Tensor FrameAutoencoderImpl::decode(const torch::Tensor& latents) {
  const int64_t h = options_.latent_size();
  detail::require(latents.defined() && latents.dim() == 4 && latents.size(1) == options_.latent_channels &&
                      latents.size(2) == h && latents.size(3) == h,
                  "FrameAutoencoder::decode: expected latents [B, " + std::to_string(options_.latent_channels) +
                      ", " + std::to_string(h) + ", " + std::to_string(h) + "], got " +
                      detail::shape_string(latents));
  const auto shape = std::vector<int64_t>{1, options_.latent_channels, 1, 1};
  const auto raw = latents * latent_std_.view(shape) + latent_mean_.view(shape);
  return (run(decoder_, raw) * 255.0).permute({0, 2, 3, 1});
}

torch::Tensor FrameAutoencoderImpl::reconstruction_loss(const torch::Tensor& images) {
  const auto target = check_images(images);
  return torch::mse_loss(run(decoder_, run(encoder_, target)), target);
}

void FrameAutoencoderImpl::set_latent_statistics(const torch::Tensor& images) {
  torch::NoGradGuard no_grad;
  const auto latents = raw_latents(images).transpose(0, 1).reshape({options_.latent_channels, -1});
  latent_mean_.copy_(latents.mean(1));
  latent_std_.copy_(latents.std(1).clamp_min(1e-3));
}

}  // namespace qwm::models
