#include "models/video_world_model.h"

#include <torch/torch.h>

#include <cmath>
#include <set>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"

namespace qwm::models {

namespace {

constexpr int64_t kTimeFeatures = 32;  // sinusoidal features of the noise level

// [B] in [0, 1] -> [B, 32]: sin / cos of t at 16 frequencies from 1 to 1,000.
torch::Tensor time_features(const torch::Tensor& t) {
  const int64_t half = kTimeFeatures / 2;
  const auto frequencies =
      torch::exp(torch::arange(half, t.options()) * (std::log(1000.0) / static_cast<double>(half - 1)));
  const auto angles = t.unsqueeze(1) * frequencies.unsqueeze(0);
  return torch::cat({angles.sin(), angles.cos()}, 1);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Options

void VideoWorldModelOptions::validate() const {
  if (cameras.empty()) throw std::invalid_argument("VideoWorldModelOptions.cameras is empty: name at least one stream");
  std::set<std::string> seen;
  for (const auto& name : cameras)
    if (name.empty() || !seen.insert(name).second || name.find('.') != std::string::npos)
      throw std::invalid_argument("VideoWorldModelOptions.cameras: '" + name + "' is empty, repeated or holds a '.'");
  autoencoder.validate();
  if (autoencoder.latent_size() % 2 != 0)
    throw std::invalid_argument("VideoWorldModelOptions: the latent side " + std::to_string(autoencoder.latent_size()) +
                                " must be even (the U-Net halves it once)");
  if (proprio_dim < 0) throw std::invalid_argument("VideoWorldModelOptions.proprio_dim must be >= 0");
  detail::require_positive(action_dim, "VideoWorldModelOptions.action_dim");
  if (vocab_size < 0) throw std::invalid_argument("VideoWorldModelOptions.vocab_size must be >= 0");
  if (vocab_size > 0) detail::require_positive(instruction_dim, "VideoWorldModelOptions.instruction_dim");
  detail::require_positive(width, "VideoWorldModelOptions.width");
  detail::require_positive(condition_dim, "VideoWorldModelOptions.condition_dim");
  detail::require_positive(action_hidden, "VideoWorldModelOptions.action_hidden");
  detail::require_positive(groups, "VideoWorldModelOptions.groups");
  if (width % groups != 0)
    throw std::invalid_argument("VideoWorldModelOptions.groups " + std::to_string(groups) + " must divide width " +
                                std::to_string(width));
  if (sampling_steps < 1 || sampling_steps > 4)
    throw std::invalid_argument("VideoWorldModelOptions.sampling_steps must be in [1, 4], got " +
                                std::to_string(sampling_steps));
  if (!(context_noise >= 0)) throw std::invalid_argument("VideoWorldModelOptions.context_noise must be >= 0");
  compute.validate();
}

void to_json(nlohmann::json& json, const VideoWorldModelOptions& o) {
  json = {{"cameras", o.cameras},
          {"autoencoder", o.autoencoder},
          {"proprio_dim", o.proprio_dim},
          {"action_dim", o.action_dim},
          {"vocab_size", o.vocab_size},
          {"instruction_dim", o.instruction_dim},
          {"width", o.width},
          {"condition_dim", o.condition_dim},
          {"action_hidden", o.action_hidden},
          {"groups", o.groups},
          {"sampling_steps", o.sampling_steps},
          {"context_noise", o.context_noise}};
}

void from_json(const nlohmann::json& json, VideoWorldModelOptions& o) {
  const std::string what = "VideoWorldModelOptions";
  detail::check_known_keys(json, {"cameras", "autoencoder", "proprio_dim", "action_dim", "vocab_size",
                                  "instruction_dim", "width", "condition_dim", "action_hidden", "groups",
                                  "sampling_steps", "context_noise"},
                           what);
  detail::read_key(json, "cameras", o.cameras, what);
  detail::read_key(json, "autoencoder", o.autoencoder, what);
  detail::read_key(json, "proprio_dim", o.proprio_dim, what);
  detail::read_key(json, "action_dim", o.action_dim, what);
  detail::read_key(json, "vocab_size", o.vocab_size, what);
  detail::read_key(json, "instruction_dim", o.instruction_dim, what);
  detail::read_key(json, "width", o.width, what);
  detail::read_key(json, "condition_dim", o.condition_dim, what);
  detail::read_key(json, "action_hidden", o.action_hidden, what);
  detail::read_key(json, "groups", o.groups, what);
  detail::read_key(json, "sampling_steps", o.sampling_steps, what);
  detail::read_key(json, "context_noise", o.context_noise, what);
  o.validate();
}

torch::Tensor predicted_frames(const torch::Tensor& current_frames, const torch::Tensor& decoded_current,
                               const torch::Tensor& decoded_predicted) {
  return (current_frames.to(decoded_predicted.scalar_type()) + decoded_predicted - decoded_current).clamp(0, 255);
}

VideoState VideoState::repeat_rows(int64_t times) const {
  auto repeat = [times](const torch::Tensor& t) { return t.defined() ? t.repeat_interleave(times, 0) : t; };
  return {repeat(latents), repeat(proprio), repeat(tokens)};
}

// The U-Net's convolutions take compute.dtype but stay NCHW: at the latent grid (16 x 16) its
// time goes to GroupNorm and the broadcast modulation, which LibTorch 1.13 runs 1.2x slower in
// channels-last (docs/performance.md, "Pixel networks: channels-last and bfloat16").
namespace {
ConvCompute unet_compute(const ConvCompute& compute) { return {compute.dtype, false}; }
}  // namespace

// ---------------------------------------------------------------------------------------------
// Adaptive residual block

namespace detail {

AdaptiveResBlockImpl::AdaptiveResBlockImpl(int64_t in, int64_t out, int64_t condition_dim, int64_t groups)
    : in_(in), out_(out), condition_dim_(condition_dim), groups_(groups) {
  reset();
}

void AdaptiveResBlockImpl::reset() {
  namespace nn = torch::nn;
  conv1_ = register_module("conv1", nn::Conv2d(nn::Conv2dOptions(in_, out_, 3).padding(1)));
  conv2_ = register_module("conv2", nn::Conv2d(nn::Conv2dOptions(out_, out_, 3).padding(1)));
  skip_ = register_module("skip", nn::Conv2d(nn::Conv2dOptions(in_, out_, 1)));
  modulation1_ = register_module("modulation1", nn::Linear(condition_dim_, 2 * in_));
  modulation2_ = register_module("modulation2", nn::Linear(condition_dim_, 2 * out_));
  torch::NoGradGuard no_grad;  // start as plain GroupNorm (gamma = beta = 0)
  for (auto* m : {&modulation1_, &modulation2_}) {
    (*m)->weight.zero_();
    (*m)->bias.zero_();
  }
}

torch::Tensor AdaptiveResBlockImpl::forward(const torch::Tensor& x, const torch::Tensor& condition) {
  auto modulate = [&](const torch::Tensor& h, torch::nn::Linear& modulation) {
    const auto scale_shift = modulation->forward(condition).unsqueeze(-1).unsqueeze(-1).chunk(2, 1);
    return torch::silu(torch::group_norm(widen(h), groups_) * (1 + scale_shift[0]) + scale_shift[1]);
  };
  const auto h = conv2d(*conv1_, modulate(x, modulation1_), compute_);
  return widen(conv2d(*skip_, x, compute_)) + widen(conv2d(*conv2_, modulate(h, modulation2_), compute_));
}

}  // namespace detail

// ---------------------------------------------------------------------------------------------
// VideoWorldModel

VideoWorldModelImpl::VideoWorldModelImpl(VideoWorldModelOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void VideoWorldModelImpl::set_compute(const ConvCompute& compute) {
  compute.validate();
  options_.compute = compute;
  for (auto& autoencoder : autoencoders_) autoencoder->set_compute(compute);
  for (auto* block : {&block_high_, &block_low_, &block_mid_, &block_up_}) (*block)->set_compute(unet_compute(compute));
}

void VideoWorldModelImpl::reset() {
  namespace nn = torch::nn;
  const auto& o = options_;
  const int64_t c = o.latent_channels(), w = o.width, cond = o.condition_dim;
  autoencoders_.clear();
  for (const auto& camera : o.cameras)
    autoencoders_.push_back(register_module("autoencoder_" + camera, FrameAutoencoder(o.autoencoder)));
  time_ = register_module("time", nn::Linear(kTimeFeatures, cond));
  action_encoder_ = register_module(
      "action_encoder", nn::Sequential(nn::Linear(o.action_dim, o.action_hidden), nn::SiLU(),
                                       nn::Linear(o.action_hidden, o.action_hidden), nn::SiLU(),
                                       nn::Linear(o.action_hidden, cond)));
  if (o.proprio_dim > 0) {
    proprio_in_ = register_module("proprio_in", nn::Linear(o.proprio_dim, cond));
    proprio_head_ = register_module(
        "proprio_head", nn::Sequential(nn::Linear(2 * w + cond, o.action_hidden), nn::SiLU(),
                                       nn::Linear(o.action_hidden, o.action_hidden), nn::SiLU(),
                                       nn::Linear(o.action_hidden, o.proprio_dim)));
  }
  if (o.vocab_size > 0) {
    instruction_ = register_module("instruction", nn::Embedding(o.vocab_size, o.instruction_dim));
    instruction_in_ = register_module("instruction_in", nn::Linear(o.instruction_dim, cond));
  }
  stem_ = register_module("stem", nn::Conv2d(nn::Conv2dOptions(2 * c, w, 3).padding(1)));
  block_high_ = register_module("block_high", detail::AdaptiveResBlock(w, w, cond, o.groups));
  down_ = register_module("down", nn::Conv2d(nn::Conv2dOptions(w, 2 * w, 3).stride(2).padding(1)));
  block_low_ = register_module("block_low", detail::AdaptiveResBlock(2 * w, 2 * w, cond, o.groups));
  block_mid_ = register_module("block_mid", detail::AdaptiveResBlock(2 * w, 2 * w, cond, o.groups));
  up_ = register_module("up", nn::Conv2d(nn::Conv2dOptions(2 * w, w, 3).padding(1)));
  block_up_ = register_module("block_up", detail::AdaptiveResBlock(2 * w, w, cond, o.groups));
  out_norm_ = register_module("out_norm", nn::GroupNorm(o.groups, w));
  out_ = register_module("out", nn::Conv2d(nn::Conv2dOptions(w, c, 3).padding(1)));
  torch::NoGradGuard no_grad;  // zero residual: an untrained model predicts the current latents
  out_->weight.zero_();
  out_->bias.zero_();
  const int64_t p = o.proprio_dim;
  proprio_mean_ = register_buffer("proprio_mean", torch::zeros({p}));
  proprio_std_ = register_buffer("proprio_std", torch::ones({p}));
  delta_mean_ = register_buffer("delta_mean", torch::zeros({p}));
  delta_std_ = register_buffer("delta_std", torch::ones({p}));
  set_compute(o.compute);
}

namespace {

// The parameters whose names start (or do not start) with "autoencoder_".
std::vector<torch::Tensor> parameters_where(torch::nn::Module& module, bool autoencoder) {
  std::vector<torch::Tensor> out;
  for (const auto& item : module.named_parameters())
    if ((item.key().rfind("autoencoder_", 0) == 0) == autoencoder) out.push_back(item.value());
  return out;
}

}  // namespace

std::vector<torch::Tensor> VideoWorldModelImpl::autoencoder_parameters() { return parameters_where(*this, true); }

std::vector<torch::Tensor> VideoWorldModelImpl::dynamics_parameters() { return parameters_where(*this, false); }

void VideoWorldModelImpl::set_proprio_statistics(const torch::Tensor& proprio, const torch::Tensor& next_proprio) {
  const int64_t p = options_.proprio_dim;
  detail::require(proprio.defined() && proprio.dim() == 2 && proprio.size(1) == p &&
                      next_proprio.sizes() == proprio.sizes() && proprio.size(0) >= 2,
                  "VideoWorldModel::set_proprio_statistics: expected proprio and next proprio [N >= 2, " +
                      std::to_string(p) + "], got " + detail::shape_string(proprio) + " and " +
                      detail::shape_string(next_proprio));
  torch::NoGradGuard no_grad;
  const auto x = proprio.to(proprio_mean_.device(), torch::kFloat32);
  const auto delta = next_proprio.to(x.device(), torch::kFloat32) - x;
  proprio_mean_.copy_(x.mean(0));
  proprio_std_.copy_(x.std(0).clamp_min(1e-4));
  delta_mean_.copy_(delta.mean(0));
  delta_std_.copy_(delta.std(0).clamp_min(1e-4));
}

VideoState VideoWorldModelImpl::encode(const PixelObservation& obs) {
  detail::require(obs.images.size() == autoencoders_.size(),
                  "VideoWorldModel::encode: " + std::to_string(obs.images.size()) + " camera images for " +
                      std::to_string(autoencoders_.size()) + " streams");
  std::vector<torch::Tensor> latents;
  for (size_t k = 0; k < autoencoders_.size(); ++k) latents.push_back(autoencoders_[k]->encode(obs.images[k]));
  VideoState state;
  state.latents = torch::cat(latents, 1);
  state.proprio = obs.proprio.defined() ? obs.proprio.to(state.latents.device(), torch::kFloat32)
                                        : torch::zeros({state.latents.size(0), 0}, state.latents.options());
  if (obs.tokens.defined()) state.tokens = obs.tokens.to(state.latents.device());
  return state;
}

std::vector<torch::Tensor> VideoWorldModelImpl::decode(const torch::Tensor& latents) {
  detail::require(latents.defined() && latents.dim() == 4 && latents.size(1) == options_.latent_channels(),
                  "VideoWorldModel::decode: expected latents [B, " + std::to_string(options_.latent_channels()) +
                      ", h, h], got " + detail::shape_string(latents));
  std::vector<torch::Tensor> images;
  const auto parts = latents.chunk(options_.streams(), 1);
  for (size_t k = 0; k < autoencoders_.size(); ++k) images.push_back(autoencoders_[k]->decode(parts[k]));
  return images;
}

void VideoWorldModelImpl::check_state(const VideoState& state, const torch::Tensor& actions,
                                      const std::string& where) const {
  const int64_t c = options_.latent_channels(), h = options_.latent_size();
  detail::require(state.latents.defined() && state.latents.dim() == 4 && state.latents.size(1) == c &&
                      state.latents.size(2) == h && state.latents.size(3) == h,
                  where + ": expected latents [B, " + std::to_string(c) + ", " + std::to_string(h) + ", " +
                      std::to_string(h) + "], got " + detail::shape_string(state.latents));
  const int64_t b = state.latents.size(0);
  detail::require(state.proprio.defined() && state.proprio.dim() == 2 && state.proprio.size(0) == b &&
                      state.proprio.size(1) == options_.proprio_dim,
                  where + ": expected proprio [" + std::to_string(b) + ", " + std::to_string(options_.proprio_dim) +
                      "], got " + detail::shape_string(state.proprio));
  detail::require(actions.defined() && actions.dim() == 2 && actions.size(0) == b &&
                      actions.size(1) == options_.action_dim,
                  where + ": expected actions [" + std::to_string(b) + ", " + std::to_string(options_.action_dim) +
                      "], got " + detail::shape_string(actions));
  if (options_.vocab_size > 0)
    detail::require(state.tokens.defined() && state.tokens.dim() == 2 && state.tokens.size(0) == b,
                    where + ": expected instruction tokens [" + std::to_string(b) + ", L], got " +
                        detail::shape_string(state.tokens));
}

torch::Tensor VideoWorldModelImpl::condition(const torch::Tensor& t, const VideoState& state,
                                             const torch::Tensor& actions) {
  auto c = time_->forward(time_features(t)) + action_encoder_->forward(actions);
  if (options_.proprio_dim > 0) c = c + proprio_in_->forward((state.proprio - proprio_mean_) / proprio_std_);
  if (options_.vocab_size > 0) c = c + instruction_in_->forward(mean_token_embedding(instruction_, state.tokens));
  return torch::silu(c);
}

std::pair<torch::Tensor, torch::Tensor> VideoWorldModelImpl::denoise(const torch::Tensor& noisy, const torch::Tensor& t,
                                                                     const VideoState& state,
                                                                     const torch::Tensor& actions) {
  check_state(state, actions, "VideoWorldModel::denoise");
  detail::require(noisy.defined() && noisy.sizes() == state.latents.sizes(),
                  "VideoWorldModel::denoise: noisy latents " + detail::shape_string(noisy) + " differ from the state's " +
                      detail::shape_string(state.latents));
  const auto c = condition(t, state, actions);
  const auto compute = unet_compute(options_.compute);
  const auto high = block_high_->forward(conv2d(*stem_, torch::cat({noisy, state.latents}, 1), compute), c);
  const auto mid = block_mid_->forward(block_low_->forward(conv2d(*down_, high, compute), c), c);
  const auto upsampled = widen(conv2d(*up_, torch::upsample_nearest2d(mid, {high.size(2), high.size(3)}), compute));
  const auto merged = block_up_->forward(torch::cat({upsampled, high}, 1), c);
  const auto clean = state.latents + widen(conv2d(*out_, torch::silu(out_norm_->forward(merged)), compute));
  torch::Tensor proprio_change;
  if (options_.proprio_dim > 0) proprio_change = proprio_head_->forward(torch::cat({mid.mean({2, 3}), c}, 1));
  else proprio_change = torch::zeros({noisy.size(0), 0}, noisy.options());
  return {clean, proprio_change};
}

VideoState VideoWorldModelImpl::sample_next(const VideoState& state, const torch::Tensor& actions, int64_t samples,
                                            const OptionalGenerator& generator, int64_t steps,
                                            double noise_scale) {
  detail::require(samples >= 1, "VideoWorldModel::sample_next: samples must be >= 1, got " + std::to_string(samples));
  const int64_t n = steps > 0 ? steps : options_.sampling_steps;
  detail::require(n <= 4, "VideoWorldModel::sample_next: at most 4 Euler steps, got " + std::to_string(n));
  check_state(state, actions, "VideoWorldModel::sample_next");
  const VideoState rows = samples == 1 ? state : state.repeat_rows(samples);
  const auto row_actions = samples == 1 ? actions : actions.repeat_interleave(samples, 0);
  auto x = noise_scale == 0 ? torch::zeros_like(rows.latents)
                            : standard_normal(rows.latents.sizes(), rows.latents.options(), generator) * noise_scale;
  torch::Tensor proprio_change;
  for (int64_t i = 0; i < n; ++i) {
    const double t = static_cast<double>(i) / static_cast<double>(n);
    auto [clean, change] = denoise(x, torch::full({x.size(0)}, t, x.options()), rows, row_actions);
    proprio_change = change;
    x = i + 1 == n ? clean : x + (clean - x) / (1.0 - t) / static_cast<double>(n);  // Euler on v = (x1 - x) / (1 - t)
  }
  return {x, rows.proprio + proprio_change * delta_std_ + delta_mean_, rows.tokens};
}

VideoLoss VideoWorldModelImpl::loss(const VideoState& state, const torch::Tensor& actions, const VideoState& next,
                                    const OptionalGenerator& generator, const torch::Tensor& stream_weights) {
  check_state(state, actions, "VideoWorldModel::loss");
  detail::require(next.latents.defined() && next.latents.sizes() == state.latents.sizes() &&
                      next.proprio.defined() && next.proprio.sizes() == state.proprio.sizes(),
                  "VideoWorldModel::loss: the next state " + detail::shape_string(next.latents) + " / " +
                      detail::shape_string(next.proprio) + " differs in shape from the state " +
                      detail::shape_string(state.latents) + " / " + detail::shape_string(state.proprio));
  const int64_t b = state.latents.size(0);
  const auto options = state.latents.options();
  VideoState context = state;
  if (options_.context_noise > 0) {
    const auto sigma = standard_uniform({b, 1, 1, 1}, options, generator) * options_.context_noise;
    context.latents = state.latents + sigma * standard_normal(state.latents.sizes(), options, generator);
  }
  const auto uniform = standard_uniform({b}, options, generator);
  const auto half = standard_uniform({b}, options, generator).lt(0.5);
  const auto t = torch::where(half, torch::zeros_like(uniform), uniform);
  const auto t4 = t.view({b, 1, 1, 1});
  const auto noisy = t4 * next.latents + (1 - t4) * standard_normal(next.latents.sizes(), options, generator);
  auto [clean, change] = denoise(noisy, t, context, actions);
  VideoLoss out;
  if (stream_weights.defined()) {
    const int64_t streams = options_.streams();
    detail::require(stream_weights.dim() == 1 && stream_weights.size(0) == streams,
                    "VideoWorldModel::loss: expected stream weights [" + std::to_string(streams) + "], got " +
                        detail::shape_string(stream_weights));
    const auto per_stream = (clean - next.latents).pow(2).view({b, streams, -1}).mean(std::vector<int64_t>{0, 2});
    out.latent = (per_stream * stream_weights.to(options)).mean();
  } else {
    out.latent = torch::mse_loss(clean, next.latents);
  }
  out.proprio = options_.proprio_dim > 0
                    ? torch::mse_loss(change, (next.proprio - state.proprio - delta_mean_) / delta_std_)
                    : torch::zeros({}, options);
  out.total = out.latent + out.proprio;
  out.prediction = {clean.detach(), (state.proprio + change.detach() * delta_std_ + delta_mean_), state.tokens};
  return out;
}

}  // namespace qwm::models
