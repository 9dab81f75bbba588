#pragma once
// The search over pixel states (docs/search.md, "From pixels"): a State layout for the pixel
// tasks and adapters from the pixel models to the search interfaces, each reading every member it
// needs, each one batched call for a whole layer of nodes.
//
// Members of a pixel search state, in this order (PixelStateLayout, C cameras):
//   0             world-model latents [B, streams * latent_channels, h, h]
//   1             proprioception [B, P] (float)
//   2             instruction tokens [B, L] (int64; [B, 0] without an instruction)
//   3 .. 3+C-1    the node's image of each camera [B, S, S, 3] (float in [0, 255]): recorded at
//                 the root, predicted below it
//   3+C .. 3+2C-1 the root's recorded image of each camera (carried down, never changed)
//   3+2C .. 3+3C-1 the root latents decoded, per camera (carried down, never changed)
// A predicted image is root image + decode(latents) - decoded root latents (docs/models.md, "Video
// world model": the motion the model predicts, added to the recorded frame).
#include <torch/types.h>

#include <cstdint>

#include "models/pixel_encoder.h"
#include "models/video_world_model.h"
#include "search/interfaces.h"

namespace qwm::search {

struct PixelStateLayout {
  int64_t cameras = 2;
  static constexpr size_t kLatents = 0, kProprio = 1, kTokens = 2;
  size_t image(int64_t camera) const { return 3 + static_cast<size_t>(camera); }
  size_t root_image(int64_t camera) const { return 3 + static_cast<size_t>(cameras + camera); }
  size_t root_decoded(int64_t camera) const { return 3 + static_cast<size_t>(2 * cameras + camera); }
  size_t members() const { return 3 + static_cast<size_t>(3 * cameras); }
  // What the agent's encoder reads of `states`: the node images, proprio and tokens.
  models::PixelObservation observation(const State& states) const;
};

// The root states of a decision from the agent's observations (images uint8 or float [B, S, S, 3]
// per camera in the model's camera order, proprio [B, P], tokens [B, L] or undefined), encoded by
// the world model once.
State make_pixel_root(models::VideoWorldModel& model, const models::PixelObservation& obs);

// An action sampler on encoder features: encodes the node images (eval mode, no gradient), then
// asks `inner` (e.g. ExpoSampler over the features) for the candidates.
class PixelFeatureSampler : public ActionSampler {
 public:
  PixelFeatureSampler(models::MultiCameraEncoder encoder, ActionSampler* inner, PixelStateLayout layout);
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override;

 private:
  models::MultiCameraEncoder encoder_;
  ActionSampler* inner_;
  PixelStateLayout layout_;
};

// A critic on encoder features (the same encoder the agent's critic trained).
class PixelFeatureCritic : public Critic {
 public:
  PixelFeatureCritic(models::MultiCameraEncoder encoder, Critic* inner, PixelStateLayout layout);
  torch::Tensor q(const State& states, const torch::Tensor& actions) override;
  Estimate q_with_spread(const State& states, const torch::Tensor& actions) override;

 private:
  models::MultiCameraEncoder encoder_;
  Critic* inner_;
  PixelStateLayout layout_;
};

// The video world model: K next latents (and proprio) per row, decoded into the next images.
// deterministic = true queries with zero noise (every sample alike: is_deterministic()).
class VideoWorldModelAdapter : public WorldModel {
 public:
  explicit VideoWorldModelAdapter(models::VideoWorldModel model, bool deterministic = false);
  State step(const State& states, const torch::Tensor& actions, int64_t k, at::Generator& generator) override;
  bool is_deterministic() const override { return deterministic_; }

 private:
  models::VideoWorldModel model_;
  bool deterministic_;
  PixelStateLayout layout_;
};

}  // namespace qwm::search
