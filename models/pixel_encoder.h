#pragma once
// The DrQ-v2 / RLPD-pixels image encoder and a multi-camera observation encoder.
//
// Image layout (everywhere in this file and in qwm/pixel_replay.h): uint8 [B, H, W, C], HWC as
// the renderer and the replay store it, H = W = image_size. With frame stacking the frames are
// concatenated on the channel (last) axis, oldest first: C = channels * frame_stack. The encoder
// permutes to [B, C, H, W] and scales to x / 255 - 0.5 itself; a float input is read as values in
// [0, 255] (e.g. images already shifted by random_shift on float data).
//
// PixelEncoder (one camera): conv 3x3 stride 2 -> ReLU -> (conv 3x3 stride 1 -> ReLU) x
// (conv_layers - 1), no padding, conv_channels each (DrQ-v2: 4 layers of 32), flatten, Linear to
// feature_dim (50), LayerNorm, tanh. Spatial sizes: 64 px -> 31 -> 29 -> 27 -> 25 (20,000 inputs
// to the Linear), 128 px -> 63 -> 61 -> 59 -> 57, 84 px -> 41 -> 39 -> 37 -> 35.
//
// Augmentation: random_shift (DrQ: replicate-pad by `pad`, random crop back to H x W, one
// independent integer shift per image) runs inside forward only when the module is in train()
// mode AND options.augment is true AND shift_pad > 0; eval() turns it off.
//
// Gradient rule (DrQ-v2, RLPD pixels): only the critic's loss trains the encoder. The critic
// update calls forward(obs) (detach = false); the actor update either reuses those features with
// .detach() or calls forward(obs, /*detach=*/true), which runs the encoder under NoGradGuard (no
// graph is kept, no gradient can reach the encoder or the instruction embedding). The TD target's
// next-observation features are computed under NoGradGuard by the caller (or with detach = true).
//
// Compute (models/module_utils.h ConvCompute, set_compute; docs/performance.md "Pixel networks:
// channels-last and bfloat16"): channels-last by default; in bfloat16 the conv trunk runs in bf16
// from the first convolution to the Linear (ReLU on a bf16 value is exact), and LayerNorm and tanh
// in float32. The features are float32 in every mode.
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/embedding.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <string>
#include <vector>

#include "models/module_utils.h"
#include "models/random.h"

namespace qwm::models {

// Random shift of a batch of images [B, H, W, C] (any dtype; the result has the input's dtype,
// layout and device): each image b is shifted by an integer (dy, dx) drawn uniformly from
// [-pad, pad]^2, pixels that come from outside the image repeat the border (replicate padding).
// Exactly "pad by `pad` with replicate, crop a random H x W window" of DrQ, done for the whole batch
// with one gather (no loop over images). pad = 0 returns the input unchanged. The shifts are drawn
// on the generator's device (so a CPU generator reproduces on CUDA too).
torch::Tensor random_shift(const torch::Tensor& images, int64_t pad,
                           const OptionalGenerator& generator = c10::nullopt);
// The same with given shifts: shifts int64 [B, 2] holding (dy, dx) in [-pad, pad] (rows of the
// output read input rows y + dy, clamped). For tests and for replaying an augmentation.
torch::Tensor shift_images(const torch::Tensor& images, const torch::Tensor& shifts);

struct PixelEncoderOptions {
  int64_t image_size = 64;     // H = W; the conv stack must leave >= 1 spatial cell (>= 16 at 4 layers)
  int64_t channels = 3;        // channels of ONE frame (3 for RGB)
  int64_t frame_stack = 1;     // frames concatenated on the channel axis: input C = channels * frame_stack
  int64_t conv_channels = 32;
  int64_t conv_layers = 4;     // the first has stride 2, the rest stride 1
  int64_t feature_dim = 50;    // output size (Linear -> LayerNorm -> tanh)
  int64_t shift_pad = 4;       // random_shift pad in train(); 0 = no augmentation
  bool augment = true;         // random_shift in train() mode (never in eval())

  void validate() const;
  int64_t input_channels() const { return channels * frame_stack; }
  int64_t conv_output_size() const;   // spatial side after the conv stack
  int64_t flat_dim() const;           // conv_channels * conv_output_size()^2
};
void to_json(nlohmann::json& json, const PixelEncoderOptions& options);
void from_json(const nlohmann::json& json, PixelEncoderOptions& options);

class PixelEncoderImpl : public torch::nn::Cloneable<PixelEncoderImpl> {
 public:
  static constexpr const char* kKind = "PixelEncoder";

  explicit PixelEncoderImpl(PixelEncoderOptions options);
  void reset() override;

  // images [B, H, W, C] (uint8, or float in [0, 255]) -> features [B, feature_dim] in (-1, 1).
  // Augments (random_shift) only in train() mode with options.augment; detach as in the file
  // comment.
  torch::Tensor forward(const torch::Tensor& images, bool detach = false,
                        const OptionalGenerator& generator = c10::nullopt);
  // The conv trunk alone, no augmentation: images [B, H, W, C] -> float [B, conv_channels, h, h].
  torch::Tensor conv_features(const torch::Tensor& images);

  // How the convolutions run (not saved: a checkpoint loads in either mode).
  void set_compute(const ConvCompute& compute);
  const ConvCompute& compute() const { return compute_; }

  const PixelEncoderOptions& options() const { return options_; }
  int64_t feature_dim() const { return options_.feature_dim; }
  const std::vector<torch::nn::Conv2d>& convs() const { return convs_; }

 private:
  torch::Tensor encode(const torch::Tensor& images, const OptionalGenerator& generator);
  torch::Tensor trunk(const torch::Tensor& images);  // conv_features in compute_.dtype

  PixelEncoderOptions options_;
  ConvCompute compute_;
  std::vector<torch::nn::Conv2d> convs_;
  torch::nn::Linear linear_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};
};
TORCH_MODULE(PixelEncoder);

// The mean of the token embeddings over the non-padding ids (0 is padding): tokens int64 [B, L]
// -> [B, E]; a row of only padding embeds to zeros. The instruction embedding of the encoder and
// of the video world model.
torch::Tensor mean_token_embedding(torch::nn::Embedding& embedding, const torch::Tensor& tokens);

// One observation bundle of a pixel task (also what qwm/pixel_replay.h samples):
struct PixelObservation {
  std::vector<torch::Tensor> images;  // one per camera, in MultiCameraEncoderOptions.cameras order,
                                      // uint8 [B, H, W, C] (C = 3 * frame_stack)
  torch::Tensor proprio;              // float [B, P]; may be undefined when P = 0
  torch::Tensor tokens;               // int64 [B, L] instruction token ids, 0 = padding; may be
                                      // undefined when there is no instruction (vocab_size = 0)
  int64_t batch_size() const { return images.empty() ? 0 : images.front().size(0); }
  PixelObservation to(const torch::Device& device) const;
};

struct MultiCameraEncoderOptions {
  std::vector<std::string> cameras{"agentview_rgb", "eye_in_hand_rgb"};  // >= 1, unique, no '.'
  PixelEncoderOptions encoder;    // the same settings for every camera (separate weights)
  int64_t proprio_dim = 0;        // P (>= 0), passed through unchanged
  int64_t vocab_size = 0;         // instruction vocabulary incl. id 0 = padding; 0 = no instruction
  int64_t instruction_dim = 16;   // E, used when vocab_size > 0

  void validate() const;
  // cameras * encoder.feature_dim + proprio_dim + (vocab_size > 0 ? instruction_dim : 0).
  int64_t feature_dim() const;
};
void to_json(nlohmann::json& json, const MultiCameraEncoderOptions& options);
void from_json(const nlohmann::json& json, MultiCameraEncoderOptions& options);

class MultiCameraEncoderImpl : public torch::nn::Cloneable<MultiCameraEncoderImpl> {
 public:
  static constexpr const char* kKind = "MultiCameraEncoder";

  explicit MultiCameraEncoderImpl(MultiCameraEncoderOptions options);
  void reset() override;

  // -> [B, feature_dim()] = concat(camera 0 features, camera 1 features, ..., proprio, instruction
  // embedding). The instruction embedding is the mean of the token embeddings over the non-padding
  // tokens (a row of only padding embeds to zeros). Augmentation and `detach` as for PixelEncoder
  // (detach also covers the instruction embedding; proprio is an input and carries no gradient
  // into the encoder either way).
  torch::Tensor forward(const PixelObservation& obs, bool detach = false,
                        const OptionalGenerator& generator = c10::nullopt);
  // tokens int64 [B, L] -> [B, instruction_dim] (masked mean). Requires vocab_size > 0.
  torch::Tensor embed_instruction(const torch::Tensor& tokens);

  const MultiCameraEncoderOptions& options() const { return options_; }
  int64_t feature_dim() const { return options_.feature_dim(); }
  PixelEncoder& camera(size_t index) { return encoders_.at(index); }
  torch::nn::Embedding& instruction_embedding() { return embedding_; }
  // Every camera's encoder (PixelEncoderImpl::set_compute).
  void set_compute(const ConvCompute& compute);
  const ConvCompute& compute() const { return encoders_.front()->compute(); }

 private:
  torch::Tensor encode(const PixelObservation& obs, const OptionalGenerator& generator);

  MultiCameraEncoderOptions options_;
  std::vector<PixelEncoder> encoders_;          // "camera_<name>", one per camera
  torch::nn::Embedding embedding_{nullptr};     // "instruction", when vocab_size > 0
};
TORCH_MODULE(MultiCameraEncoder);

}  // namespace qwm::models
