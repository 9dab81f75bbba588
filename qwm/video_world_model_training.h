#pragma once
// Training the video world model (`qwm train-vwm`; docs/models.md, "Video world model"): first
// one autoencoder per camera by reconstruction, then (autoencoders frozen, every frame encoded
// once into a latent cache, as the paper caches Wan2.2's VAE latents) the flow-matching denoiser
// and the proprio head on the demos' transitions. Whole demos are held out for validation. The
// run folder holds a training checkpoint, so an interrupted training resumes where it stopped.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "models/video_world_model.h"
#include "qwm/pixel_replay.h"
#include "qwm/video_quality.h"

namespace qwm {

class ProcessGroup;

struct VideoWorldModelTrainingOptions {
  models::VideoWorldModelOptions model;  // proprio_dim, action_dim come from the data
  int64_t autoencoder_steps = 3000;
  int64_t steps = 10000;                 // denoiser steps
  int64_t batch = 32;
  double autoencoder_lr = 1e-3;
  double lr = 3e-4;
  // Transitions per training clip. Beyond the first, each step's context is the model's own
  // (detached) clean prediction of the step before, so training sees what an open-loop rollout
  // feeds the model; 1 = single transitions, 4 = the paper's 5-frame clips.
  int64_t clip_length = 1;
  // Weigh each camera's latent error by the inverse of its mean squared latent change over the
  // training transitions (stream_balance_weights), so that a stream where little moves (the fixed
  // agentview camera) counts as much as one that changes a lot (the wrist camera).
  bool balance_streams = true;
  double validation_fraction = 0.1;      // of the demos (at least one when there are two)
  std::vector<int64_t> horizons{1, 2, 4};
  int64_t eval_windows = 64;             // held-out windows scored per evaluation
  int64_t eval_every = 1000;             // denoiser steps between evaluations (0: only at the end)
  int64_t checkpoint_every = 500;        // steps (either stage) between training checkpoints
  int64_t bucket_kb = 25600;             // several processes: gradient bucket size (qwm/gradient_buckets.h)
  uint64_t seed = 0;
};

// Which demos train and which are held out, as indices into the file's demos: whole demos, in the
// order of a permutation seeded with `seed`; validation_fraction of them (at least one when there
// are two) are held out. validation_fraction 0: none, and the training demos are scored.
struct VideoDemoSplit {
  std::vector<int64_t> train, validation;
};
VideoDemoSplit split_video_demos(int64_t demos, double validation_fraction, uint64_t seed);

// Data-parallel training (`qwm launch`, docs/distributed.md): rank r of W holds only its shard of
// the demos, the training demos at positions r, r + W, ... of split.train, and rank 0 also the
// validation demos. demos_of_rank lists them in that order (training first).
std::vector<int64_t> demos_of_rank(const VideoDemoSplit& split, int rank, int world_size);
struct VideoShard {
  ProcessGroup* group = nullptr;
  VideoDemoSplit local;  // indices into this rank's frames; validation only on rank 0
  VideoDemoSplit whole;  // the split of the file, for the report
};

// The frames of `demos` (images per camera at their stored size, proprio, actions, tokens).
VideoFrames video_frames_from_demos(const std::vector<PixelDemo>& demos);

struct VideoTrainingReport {
  int64_t train_demos = 0, validation_demos = 0, train_frames = 0;
  int64_t autoencoder_steps = 0, steps = 0;
  double seconds = 0;                   // training time of this process (a resumed run adds up)
  double autoencoder_loss = 0, loss = 0;  // the last training losses
  std::vector<double> reconstruction_psnr;  // per stream, autoencoder round trip on held-out frames
  OpenLoopQuality quality;              // held-out, at the end
  std::vector<int64_t> validation_starts;
};

// One progress line's content: stage "autoencoder" or "dynamics", step of total, the loss, and
// the held-out quality when an evaluation just ran (windows > 0).
struct VideoTrainingProgress {
  std::string stage;
  int64_t step = 0, total = 0;
  double loss = 0;
  const OpenLoopQuality* quality = nullptr;
};

// Trains (or, with resume, continues from `checkpoint_path`) and returns the model. The training
// checkpoint (model, optimisers, counters, generator) is rewritten atomically every
// checkpoint_every steps and at the end. With a shard, every rank trains on batches of its own
// demos, the gradients are averaged over the ranks, rank 0 alone evaluates, reports progress and
// writes the checkpoint, and every rank's generator restarts at each checkpoint from a seed of the
// run's seed, its rank and the step, so that a resumed run equals the uninterrupted one. Throws std::invalid_argument for data that cannot train
// a model (fewer than 2 demos, a demo shorter than the longest horizon + 1 frames, image sizes that
// differ from the model's).
models::VideoWorldModel train_video_world_model(const VideoFrames& frames, const VideoWorldModelTrainingOptions& options,
                                                const std::string& checkpoint_path, bool resume,
                                                VideoTrainingReport& report,
                                                const std::function<void(const VideoTrainingProgress&)>& progress = {},
                                                const VideoShard* shard = nullptr);

// Every frame's latents [F, C, h, h] (chunks of 256 frames, no gradient).
torch::Tensor encode_frames(models::VideoWorldModel& model, const VideoFrames& frames);

// The loss weights of balance_streams: w_k proportional to 1 / (mean squared change of stream k's
// latents from frame s to s + 1 over `starts`), normalised to mean 1. latents [F, streams * c, h, h].
torch::Tensor stream_balance_weights(const torch::Tensor& latents, const torch::Tensor& starts, int64_t streams);

}  // namespace qwm
