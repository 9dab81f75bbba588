#include "models/pixel_encoder.h"

#include <torch/torch.h>

#include <cmath>
#include <set>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"

namespace qwm::models {

// ---------------------------------------------------------------------------------------------
// Random shift

torch::Tensor shift_images(const torch::Tensor& images, const torch::Tensor& shifts) {
  detail::require(images.defined() && images.dim() == 4,
                  "shift_images: expected images [B, H, W, C], got " + detail::shape_string(images));
  const int64_t batch = images.size(0), height = images.size(1), width = images.size(2),
                channels = images.size(3);
  detail::require(shifts.defined() && shifts.dim() == 2 && shifts.size(0) == batch && shifts.size(1) == 2,
                  "shift_images: expected shifts [" + std::to_string(batch) + ", 2], got " +
                      detail::shape_string(shifts));
  const auto index_options = torch::TensorOptions().dtype(torch::kLong).device(images.device());
  const torch::Tensor s = shifts.to(index_options);
  // Source row / column of every output row / column, clamped to the border (= replicate padding).
  const torch::Tensor rows =
      (torch::arange(height, index_options).unsqueeze(0) + s.narrow(1, 0, 1)).clamp(0, height - 1);  // [B, H]
  const torch::Tensor cols =
      (torch::arange(width, index_options).unsqueeze(0) + s.narrow(1, 1, 1)).clamp(0, width - 1);    // [B, W]
  const torch::Tensor source = (rows.unsqueeze(2) * width + cols.unsqueeze(1)).reshape({batch, height * width, 1});
  return images.reshape({batch, height * width, channels})
      .gather(1, source.expand({batch, height * width, channels}))
      .reshape({batch, height, width, channels});
}

torch::Tensor random_shift(const torch::Tensor& images, int64_t pad, const OptionalGenerator& generator) {
  detail::require(pad >= 0, "random_shift: pad must be >= 0, got " + std::to_string(pad));
  detail::require(images.defined() && images.dim() == 4,
                  "random_shift: expected images [B, H, W, C], got " + detail::shape_string(images));
  if (pad == 0) return images;
  const int64_t batch = images.size(0);
  const auto cpu_long = torch::TensorOptions().dtype(torch::kLong);
  torch::Tensor shifts;
  if (generator.has_value())
    shifts = torch::randint(-pad, pad + 1, {batch, 2}, *generator, cpu_long.device(generator->device()));
  else
    shifts = torch::randint(-pad, pad + 1, {batch, 2}, cpu_long.device(images.device()));
  return shift_images(images, shifts);
}

// ---------------------------------------------------------------------------------------------
// PixelEncoderOptions

int64_t PixelEncoderOptions::conv_output_size() const {
  // 3x3, no padding: stride 2 first ((n - 3) / 2 + 1), then stride 1 (n - 2).
  int64_t side = (image_size - 3) / 2 + 1;
  for (int64_t layer = 1; layer < conv_layers; ++layer) side -= 2;
  return side;
}

int64_t PixelEncoderOptions::flat_dim() const {
  const int64_t side = conv_output_size();
  return conv_channels * side * side;
}

void PixelEncoderOptions::validate() const {
  detail::require_positive(image_size, "PixelEncoderOptions.image_size");
  detail::require_positive(channels, "PixelEncoderOptions.channels");
  detail::require_positive(frame_stack, "PixelEncoderOptions.frame_stack");
  detail::require_positive(conv_channels, "PixelEncoderOptions.conv_channels");
  detail::require_positive(conv_layers, "PixelEncoderOptions.conv_layers");
  detail::require_positive(feature_dim, "PixelEncoderOptions.feature_dim");
  if (shift_pad < 0)
    throw std::invalid_argument("PixelEncoderOptions.shift_pad must be >= 0, got " + std::to_string(shift_pad));
  if (image_size < 3 || conv_output_size() < 1)
    throw std::invalid_argument(
        "PixelEncoderOptions.image_size " + std::to_string(image_size) + " is too small for " +
        std::to_string(conv_layers) + " conv layers (3x3, first stride 2): the stack must leave >= 1 "
        "spatial cell; use image_size >= " + std::to_string(2 * (2 * (conv_layers - 1) + 1) + 1) +
        " or fewer conv_layers");
}

void to_json(nlohmann::json& json, const PixelEncoderOptions& o) {
  json = {{"image_size", o.image_size},       {"channels", o.channels},
          {"frame_stack", o.frame_stack},     {"conv_channels", o.conv_channels},
          {"conv_layers", o.conv_layers},     {"feature_dim", o.feature_dim},
          {"shift_pad", o.shift_pad},         {"augment", o.augment}};
}

void from_json(const nlohmann::json& json, PixelEncoderOptions& o) {
  const std::string what = "PixelEncoderOptions";
  detail::check_known_keys(json, {"image_size", "channels", "frame_stack", "conv_channels",
                                  "conv_layers", "feature_dim", "shift_pad", "augment"}, what);
  detail::read_key(json, "image_size", o.image_size, what);
  detail::read_key(json, "channels", o.channels, what);
  detail::read_key(json, "frame_stack", o.frame_stack, what);
  detail::read_key(json, "conv_channels", o.conv_channels, what);
  detail::read_key(json, "conv_layers", o.conv_layers, what);
  detail::read_key(json, "feature_dim", o.feature_dim, what);
  detail::read_key(json, "shift_pad", o.shift_pad, what);
  detail::read_key(json, "augment", o.augment, what);
  o.validate();
}

// ---------------------------------------------------------------------------------------------
// PixelEncoder

PixelEncoderImpl::PixelEncoderImpl(PixelEncoderOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void PixelEncoderImpl::reset() {
  convs_.clear();
  int64_t in = options_.input_channels();
  for (int64_t i = 0; i < options_.conv_layers; ++i) {
    auto conv = torch::nn::Conv2d(
        torch::nn::Conv2dOptions(in, options_.conv_channels, 3).stride(i == 0 ? 2 : 1));
    convs_.push_back(register_module("conv" + std::to_string(i), conv));
    in = options_.conv_channels;
  }
  linear_ = register_module("linear", torch::nn::Linear(options_.flat_dim(), options_.feature_dim));
  norm_ = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({options_.feature_dim})));
  // DrQ-v2's weight_init: orthogonal weights (ReLU gain for the convs), zero biases.
  torch::NoGradGuard no_grad;
  for (auto& conv : convs_) {
    torch::nn::init::orthogonal_(conv->weight, std::sqrt(2.0));
    conv->bias.zero_();
  }
  torch::nn::init::orthogonal_(linear_->weight, 1.0);
  linear_->bias.zero_();
}

void PixelEncoderImpl::set_compute(const ConvCompute& compute) {
  compute.validate();
  detail::require(!compute.low_precision() || linear_->weight.scalar_type() == torch::kFloat32,
                  "PixelEncoder::set_compute: bfloat16 compute needs float32 parameters (the master weights)");
  compute_ = compute;
}

torch::Tensor PixelEncoderImpl::conv_features(const torch::Tensor& images) { return widen(trunk(images)); }

torch::Tensor PixelEncoderImpl::trunk(const torch::Tensor& images) {
  const int64_t size = options_.image_size, channels = options_.input_channels();
  detail::require(images.defined() && images.dim() == 4 && images.size(1) == size &&
                      images.size(2) == size && images.size(3) == channels,
                  "PixelEncoder: expected images [B, " + std::to_string(size) + ", " + std::to_string(size) +
                      ", " + std::to_string(channels) + "] (HWC, channels = " +
                      std::to_string(options_.channels) + " x frame_stack " +
                      std::to_string(options_.frame_stack) + "), got " + detail::shape_string(images));
  torch::Tensor h = images.permute({0, 3, 1, 2}).to(linear_->weight.scalar_type()).div(255.0).sub(0.5);
  for (auto& conv : convs_) h = torch::relu(conv2d(*conv, h, compute_));
  return h;
}

torch::Tensor PixelEncoderImpl::encode(const torch::Tensor& images, const OptionalGenerator& generator) {
  const bool shift = is_training() && options_.augment && options_.shift_pad > 0;
  const torch::Tensor input = shift ? random_shift(images, options_.shift_pad, generator) : images;
  return torch::tanh(norm_->forward(linear(*linear_, trunk(input).flatten(1), compute_)));
}

torch::Tensor PixelEncoderImpl::forward(const torch::Tensor& images, bool detach,
                                        const OptionalGenerator& generator) {
  if (!detach) return encode(images, generator);
  torch::NoGradGuard no_grad;
  return encode(images, generator);
}

// ---------------------------------------------------------------------------------------------
// PixelObservation

PixelObservation PixelObservation::to(const torch::Device& device) const {
  PixelObservation moved;
  for (const auto& image : images) moved.images.push_back(image.to(device));
  if (proprio.defined()) moved.proprio = proprio.to(device);
  if (tokens.defined()) moved.tokens = tokens.to(device);
  return moved;
}

// ---------------------------------------------------------------------------------------------
// MultiCameraEncoderOptions

void MultiCameraEncoderOptions::validate() const {
  if (cameras.empty()) throw std::invalid_argument("MultiCameraEncoderOptions.cameras is empty: name at least one camera");
  std::set<std::string> seen;
  for (size_t i = 0; i < cameras.size(); ++i) {
    const std::string& name = cameras[i];
    if (name.empty() || name.find('.') != std::string::npos)
      throw std::invalid_argument("MultiCameraEncoderOptions.cameras[" + std::to_string(i) + "] '" + name +
                                  "' must be non-empty and contain no '.'");
    if (!seen.insert(name).second)
      throw std::invalid_argument("MultiCameraEncoderOptions.cameras lists '" + name + "' twice");
  }
  encoder.validate();
  if (proprio_dim < 0)
    throw std::invalid_argument("MultiCameraEncoderOptions.proprio_dim must be >= 0, got " + std::to_string(proprio_dim));
  if (vocab_size < 0)
    throw std::invalid_argument("MultiCameraEncoderOptions.vocab_size must be >= 0, got " + std::to_string(vocab_size));
  if (vocab_size == 1)
    throw std::invalid_argument("MultiCameraEncoderOptions.vocab_size 1 holds only the padding id 0: use 0 "
                                "(no instruction) or >= 2");
  if (vocab_size > 0) detail::require_positive(instruction_dim, "MultiCameraEncoderOptions.instruction_dim");
}

int64_t MultiCameraEncoderOptions::feature_dim() const {
  return static_cast<int64_t>(cameras.size()) * encoder.feature_dim + proprio_dim +
         (vocab_size > 0 ? instruction_dim : 0);
}

void to_json(nlohmann::json& json, const MultiCameraEncoderOptions& o) {
  json = {{"cameras", o.cameras},         {"encoder", o.encoder},
          {"proprio_dim", o.proprio_dim}, {"vocab_size", o.vocab_size},
          {"instruction_dim", o.instruction_dim}};
}

void from_json(const nlohmann::json& json, MultiCameraEncoderOptions& o) {
  const std::string what = "MultiCameraEncoderOptions";
  detail::check_known_keys(json, {"cameras", "encoder", "proprio_dim", "vocab_size", "instruction_dim"}, what);
  detail::read_key(json, "cameras", o.cameras, what);
  detail::read_key(json, "encoder", o.encoder, what);
  detail::read_key(json, "proprio_dim", o.proprio_dim, what);
  detail::read_key(json, "vocab_size", o.vocab_size, what);
  detail::read_key(json, "instruction_dim", o.instruction_dim, what);
  o.validate();
}

// ---------------------------------------------------------------------------------------------
// MultiCameraEncoder

void MultiCameraEncoderImpl::set_compute(const ConvCompute& compute) {
  for (auto& encoder : encoders_) encoder->set_compute(compute);
}

MultiCameraEncoderImpl::MultiCameraEncoderImpl(MultiCameraEncoderOptions options)
    : options_(std::move(options)) {
  options_.validate();
  reset();
}

void MultiCameraEncoderImpl::reset() {
  encoders_.clear();
  for (const auto& name : options_.cameras)
    encoders_.push_back(register_module("camera_" + name, PixelEncoder(options_.encoder)));
  if (options_.vocab_size > 0)
    embedding_ = register_module(
        "instruction", torch::nn::Embedding(torch::nn::EmbeddingOptions(options_.vocab_size, options_.instruction_dim)
                                                .padding_idx(0)));
}

torch::Tensor MultiCameraEncoderImpl::embed_instruction(const torch::Tensor& tokens) {
  detail::require(options_.vocab_size > 0, "MultiCameraEncoder: no instruction embedding (vocab_size = 0)");
  detail::require(tokens.defined() && tokens.dim() == 2,
                  "MultiCameraEncoder: expected instruction tokens [B, L], got " + detail::shape_string(tokens));
  const torch::Tensor ids = tokens.to(torch::kLong);
  if (ids.is_cpu() && ids.numel() > 0) {
    // One check per call, CPU only (a device tensor would sync here).
    const int64_t low = ids.min().item<int64_t>(), high = ids.max().item<int64_t>();
    detail::require(low >= 0 && high < options_.vocab_size,
                    "MultiCameraEncoder: token ids must be in [0, " + std::to_string(options_.vocab_size) +
                        "), got [" + std::to_string(low) + ", " + std::to_string(high) + "]");
  }
  return mean_token_embedding(embedding_, ids);
}

torch::Tensor mean_token_embedding(torch::nn::Embedding& embedding, const torch::Tensor& tokens) {
  const torch::Tensor ids = tokens.to(torch::kLong);
  const torch::Tensor embedded = embedding->forward(ids);                          // [B, L, E]
  const torch::Tensor mask = ids.ne(0).to(embedded.scalar_type()).unsqueeze(-1);   // [B, L, 1]
  return (embedded * mask).sum(1) / mask.sum(1).clamp_min(1.0);
}

torch::Tensor MultiCameraEncoderImpl::encode(const PixelObservation& obs, const OptionalGenerator& generator) {
  detail::require(obs.images.size() == encoders_.size(),
                  "MultiCameraEncoder: expected " + std::to_string(encoders_.size()) + " camera images, got " +
                      std::to_string(obs.images.size()));
  const int64_t batch = obs.batch_size();
  std::vector<torch::Tensor> parts;
  parts.reserve(encoders_.size() + 2);
  for (size_t k = 0; k < encoders_.size(); ++k) {
    detail::require(obs.images[k].defined() && obs.images[k].size(0) == batch,
                    "MultiCameraEncoder: camera '" + options_.cameras[k] + "' images " +
                        detail::shape_string(obs.images[k]) + " do not have batch " + std::to_string(batch));
    parts.push_back(encoders_[k]->forward(obs.images[k], /*detach=*/false, generator));
  }
  const auto dtype = parts.front().scalar_type();
  if (options_.proprio_dim > 0) {
    detail::require(obs.proprio.defined() && obs.proprio.dim() == 2 && obs.proprio.size(0) == batch &&
                        obs.proprio.size(1) == options_.proprio_dim,
                    "MultiCameraEncoder: expected proprio [" + std::to_string(batch) + ", " +
                        std::to_string(options_.proprio_dim) + "], got " + detail::shape_string(obs.proprio));
    parts.push_back(obs.proprio.to(dtype));
  }
  if (options_.vocab_size > 0) {
    detail::require(obs.tokens.defined() && obs.tokens.dim() == 2 && obs.tokens.size(0) == batch,
                    "MultiCameraEncoder: expected instruction tokens [" + std::to_string(batch) + ", L], got " +
                        detail::shape_string(obs.tokens));
    parts.push_back(embed_instruction(obs.tokens));
  }
  return torch::cat(parts, 1);
}

torch::Tensor MultiCameraEncoderImpl::forward(const PixelObservation& obs, bool detach,
                                              const OptionalGenerator& generator) {
  if (!detach) return encode(obs, generator);
  torch::NoGradGuard no_grad;
  return encode(obs, generator);
}

}  // namespace qwm::models
