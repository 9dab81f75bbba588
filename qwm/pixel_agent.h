#pragma once
// A learner from pixels (docs/training.md "From pixels"): the DrQ-v2 / RLPD-pixels encoder in
// front of an ordinary state agent (RLPD or EXPO). The inner agent sees the encoder's features as
// its state; the critic's loss trains the encoder (random-shift augmented), the actor and the edit
// policy read detached features, the TD target reads the next observation's features without
// gradient (DrQ-v2: no target encoder). Acting runs the encoder in eval mode (no augmentation).
//
//   PixelAgent agent(config, proprio_dim, action_dim);
//   auto actions = agent.act(obs, ActMode::Sample);                 // PixelObservation -> [B, A]
//   auto metrics = agent.update(replay.sample(batch, utd, agent.generator()), utd);
#include <torch/types.h>

#include <memory>

#include "models/pixel_encoder.h"
#include "qwm/agent.h"
#include "qwm/pixel_replay.h"
#include "qwm/run_config.h"
#include "qwm/torchscript_export.h"

namespace torch::optim {
class Adam;
}

namespace qwm {

// The encoder options a run's pixel section describes (vocab_size from the pixel tasks).
models::MultiCameraEncoderOptions pixel_encoder_options(const RunConfig& config, int64_t proprio_dim);

class PixelAgent {
 public:
  // Throws std::invalid_argument on a bad pixel section. The search is PixelSearchPolicy's
  // (qwm/pixel_search_policy.h).
  PixelAgent(const RunConfig& config, int64_t proprio_dim, int64_t action_dim);
  ~PixelAgent();

  torch::Tensor act(const models::PixelObservation& obs, ActMode mode);
  // `utd` critic updates (one per minibatch of `batch`), then one policy update on the last.
  Metrics update(const PixelBatch& batch, int64_t utd);
  Metrics update_critic(const PixelBatch& minibatch);
  Metrics update_policy(const PixelBatch& minibatch);

  // The acting policy (encoder + the inner agent's policy, act(obs, Eval)) as TorchScript:
  // forward(<camera> uint8 [B, S, S, 3]..., proprio [B, P], tokens [B, L]) -> actions [B, A], and,
  // when the inner policy has it (EXPO), act_from_noise(..., noise) (qwm/torchscript_export.h).
  void export_policy(const std::string& path, const ExportMetadata& metadata);

  void save(torch::serialize::OutputArchive& archive) const;
  void load(torch::serialize::InputArchive& archive);  // std::runtime_error on a mismatch

  Agent& inner() { return *inner_; }
  models::MultiCameraEncoder& encoder() { return encoder_; }
  at::Generator& generator() { return inner_->generator(); }
  const torch::Device& device() const { return inner_->device(); }
  int64_t feature_dim() const { return feature_dim_; }

 private:
  // Features of obs (augmented, with gradient) and of next_obs (augmented, no gradient).
  Batch encode(const PixelBatch& minibatch, bool with_gradient);

  int64_t feature_dim_ = 0;
  models::MultiCameraEncoder encoder_{nullptr};
  std::unique_ptr<Agent> inner_;
  std::unique_ptr<torch::optim::Adam> encoder_optimizer_;
};

}  // namespace qwm
