#pragma once
// The action-conditioned video world model of the pixel tasks (docs/models.md, "Video world
// model"): the paper's structure (a frozen autoencoder's latent space, a flow-matching denoiser
// conditioned on the current frame, the action through a 3-layer MLP, and the instruction),
// shrunk to what trains on two CPU cores.
//
// State (VideoState): the latents of every camera stream concatenated on the channel axis,
// [B, streams * latent_channels, h, h] (each stream from its own FrameAutoencoder, standardised),
// the proprioception [B, P] and the instruction tokens [B, L].
//
// Denoiser: a two-level U-Net over the latent grid. Input: the noisy next latents of every
// stream concatenated with the current latents (channel concatenation). Every residual block
// normalises with GroupNorm and then scales and shifts by (1 + gamma, beta) computed from the
// conditioning vector c = SiLU(time embedding + action encoder(a) + instruction embedding +
// Linear(proprio)) (adaptive group norm, as DiT / EDM's U-Nets inject the noise level), so the
// action and the noise level reach every block. The output is the predicted CLEAN next latents,
// as a residual on the current ones (x1 = current + out, out zero at initialisation: an untrained
// model predicts "nothing moves"). A head on the pooled bottleneck and c predicts the normalised
// change of proprioception.
//
// Flow matching (linear path): x_t = t x1 + (1 - t) noise, t in [0, 1]; the loss is the MSE of
// the clean prediction (equivalent to velocity matching up to a weight), with t = 0 for half of
// each batch (where a 1-step sample queries) and uniform for the other half. Sampling: Euler
// steps from noise on t = 0, 1/n, ..., with v = (x1_hat - x_t) / (1 - t); one step returns the
// clean prediction at t = 0 itself. K samples come from K independent noise draws. Context-noise
// augmentation: during training the current latents get Gaussian noise of a std drawn uniformly
// in [0, context_noise] per row, so the model learns to predict from imperfect (its own) frames.
//
// Compute (models/module_utils.h ConvCompute; docs/performance.md "Pixel networks: channels-last
// and bfloat16"): options.compute (not saved: a checkpoint loads in either mode) or set_compute,
// for the autoencoders (dtype and layout) and the U-Net (dtype only: it stays NCHW, which measured
// faster at the latent grid). In bfloat16 only the convolutions see bf16; GroupNorm, the
// modulation, SiLU, the residual sums, the small MLPs (time, action, proprio, instruction: a few
// thousand FLOPs a row) and the loss stay float32.
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <string>
#include <vector>

#include "models/frame_autoencoder.h"
#include "models/pixel_encoder.h"
#include "models/random.h"

namespace qwm::models {

struct VideoWorldModelOptions {
  std::vector<std::string> cameras{"agentview_rgb", "eye_in_hand_rgb"};  // >= 1 streams
  FrameAutoencoderOptions autoencoder;  // one per camera (separate weights); latent side even
  int64_t proprio_dim = 0;              // P (>= 0): predicted next proprioception
  int64_t action_dim = 7;
  int64_t vocab_size = 0;               // instruction vocabulary incl. 0 = padding; 0 = none
  int64_t instruction_dim = 16;
  int64_t width = 64;                   // U-Net channels at the latent resolution (2 x at half)
  int64_t condition_dim = 128;          // c, the vector every block is modulated by
  int64_t action_hidden = 128;          // the 3-layer action encoder: A -> hidden -> hidden -> c
  int64_t groups = 8;                   // GroupNorm groups (divide width)
  int64_t sampling_steps = 1;           // Euler steps at inference, 1 to 4
  double context_noise = 0.1;           // max std of the training noise on the current latents
  // How the convolutions run: a runtime choice, neither written to JSON nor read from it
  // (load_run_config sets it from compute.*; a loaded checkpoint has the default).
  ConvCompute compute;

  void validate() const;
  int64_t streams() const { return static_cast<int64_t>(cameras.size()); }
  int64_t latent_channels() const { return streams() * autoencoder.latent_channels; }  // all streams
  int64_t latent_size() const { return autoencoder.latent_size(); }
};
void to_json(nlohmann::json& json, const VideoWorldModelOptions& options);
void from_json(const nlohmann::json& json, VideoWorldModelOptions& options);

struct VideoState {
  torch::Tensor latents;  // [B, streams * latent_channels, h, h], standardised
  torch::Tensor proprio;  // [B, P] (raw units); [B, 0] when P = 0
  torch::Tensor tokens;   // [B, L] int64, or undefined without an instruction
  int64_t batch_size() const { return latents.defined() ? latents.size(0) : 0; }
  VideoState repeat_rows(int64_t times) const;  // row b -> rows b * times .. b * times + times - 1
};

struct VideoLoss {
  torch::Tensor total, latent, proprio;  // scalars; total = latent + proprio
  VideoState prediction;                 // the clean prediction the loss scored (detached)
};

// Predicted frames of one stream as the change the model predicts added to the recorded frame:
// current + decode(predicted latents) - decode(current latents), clamped to [0, 255] (float images
// [B, H, W, 3]). What the autoencoder cannot reproduce of a static background cancels out, so a
// model that predicts "no motion" gives back the current frame exactly.
torch::Tensor predicted_frames(const torch::Tensor& current_frames, const torch::Tensor& decoded_current,
                               const torch::Tensor& decoded_predicted);

namespace detail {
// A residual block whose GroupNorms are scaled and shifted from the conditioning vector.
class AdaptiveResBlockImpl : public torch::nn::Cloneable<AdaptiveResBlockImpl> {
 public:
  AdaptiveResBlockImpl(int64_t in, int64_t out, int64_t condition_dim, int64_t groups);
  void reset() override;
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& condition);  // -> float32
  void set_compute(const ConvCompute& compute) { compute_ = compute; }

 private:
  int64_t in_, out_, condition_dim_, groups_;
  ConvCompute compute_;
  torch::nn::Conv2d conv1_{nullptr}, conv2_{nullptr}, skip_{nullptr};
  torch::nn::Linear modulation1_{nullptr}, modulation2_{nullptr};  // c -> (gamma, beta)
};
TORCH_MODULE(AdaptiveResBlock);
}  // namespace detail

class VideoWorldModelImpl : public torch::nn::Cloneable<VideoWorldModelImpl> {
 public:
  static constexpr const char* kKind = "VideoWorldModel";

  explicit VideoWorldModelImpl(VideoWorldModelOptions options);
  void reset() override;

  // Images per camera (uint8 [B, H, W, 3]), proprio, tokens -> the latent state.
  VideoState encode(const PixelObservation& obs);
  // Latents [B, streams * latent_channels, h, h] -> per camera float images [B, H, W, 3] in [0, 255].
  std::vector<torch::Tensor> decode(const torch::Tensor& latents);

  // The clean next-latent prediction and the normalised proprio change at noise level t [B]:
  // noisy [B, C, h, h] (C = latent_channels()), state and actions [B, A].
  std::pair<torch::Tensor, torch::Tensor> denoise(const torch::Tensor& noisy, const torch::Tensor& t,
                                                  const VideoState& state, const torch::Tensor& actions);
  // `samples` next states per row (rows b * samples + k), from independent noise, with
  // options.sampling_steps Euler steps (or `steps` when > 0). noise_scale scales the initial
  // noise: 0 gives the deterministic prediction from the noise distribution's centre.
  VideoState sample_next(const VideoState& state, const torch::Tensor& actions, int64_t samples = 1,
                         const OptionalGenerator& generator = c10::nullopt, int64_t steps = 0,
                         double noise_scale = 1.0);
  // The flow-matching loss of transitions state --actions--> next (context noise included).
  // stream_weights [streams] scales each camera's latent error (undefined: 1 each); the latent
  // loss is the mean over streams of weight * that stream's mean squared error.
  VideoLoss loss(const VideoState& state, const torch::Tensor& actions, const VideoState& next,
                 const OptionalGenerator& generator = c10::nullopt, const torch::Tensor& stream_weights = {});

  // Proprio standardisation for the head: statistics of proprio [N, P] and of its change [N, P].
  void set_proprio_statistics(const torch::Tensor& proprio, const torch::Tensor& next_proprio);

  // How the convolutions run, here and in the autoencoders (options().compute follows).
  void set_compute(const ConvCompute& compute);

  const VideoWorldModelOptions& options() const { return options_; }
  FrameAutoencoder& autoencoder(size_t camera) { return autoencoders_.at(camera); }
  // The autoencoders' parameters (stage 1, frozen after it) and the denoiser's (everything else,
  // stage 2), for the two optimisers.
  std::vector<torch::Tensor> autoencoder_parameters();
  std::vector<torch::Tensor> dynamics_parameters();

 private:
  torch::Tensor condition(const torch::Tensor& t, const VideoState& state, const torch::Tensor& actions);
  void check_state(const VideoState& state, const torch::Tensor& actions, const std::string& where) const;

  VideoWorldModelOptions options_;
  std::vector<FrameAutoencoder> autoencoders_;  // "autoencoder_<camera>"
  torch::nn::Linear time_{nullptr}, proprio_in_{nullptr};
  torch::nn::Sequential action_encoder_{nullptr}, proprio_head_{nullptr};
  torch::nn::Embedding instruction_{nullptr};
  torch::nn::Linear instruction_in_{nullptr};
  torch::nn::Conv2d stem_{nullptr}, down_{nullptr}, up_{nullptr}, out_{nullptr};
  detail::AdaptiveResBlock block_high_{nullptr}, block_low_{nullptr}, block_mid_{nullptr}, block_up_{nullptr};
  torch::nn::GroupNorm out_norm_{nullptr};
  torch::Tensor proprio_mean_, proprio_std_, delta_mean_, delta_std_;  // buffers [P]
};
TORCH_MODULE(VideoWorldModel);

}  // namespace qwm::models
