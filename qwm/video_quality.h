#pragma once
// How good a video world model's pictures are (docs/models.md, "Video world model"): PSNR and SSIM
// of predicted frames against the recorded ones, and the open-loop quality of a model over
// held-out demos next to the copy-the-current-frame baseline.
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "models/video_world_model.h"

namespace qwm {

// Mean over the batch of the per-image PSNR in dB of images [B, H, W, C] (uint8 or float in
// [0, 255]); an exact match counts as 100 dB.
double mean_psnr(const torch::Tensor& predicted, const torch::Tensor& truth);
// Mean SSIM (Wang et al. 2004: 11 x 11 Gaussian window, sigma 1.5, K1 = 0.01, K2 = 0.03, on the
// [0, 255] range, each channel separately, valid windows only), over channels and the batch.
double mean_ssim(const torch::Tensor& predicted, const torch::Tensor& truth);

// Frames of demos back to back, what the world model trains on and is scored on.
struct VideoFrames {
  std::vector<torch::Tensor> images;  // per camera uint8 [F, S, S, 3]
  torch::Tensor proprio;              // [F, P] float
  torch::Tensor actions;              // [F, A]: row f is the action leaving frame f (unused at a demo's last frame)
  torch::Tensor tokens;               // [F, L] int64, or undefined
  std::vector<int64_t> demo_starts, demo_lengths;  // in frames
  int64_t frames() const { return proprio.defined() ? proprio.size(0) : 0; }
};

// The world-model state of frames `index` (int64 [M] on the CPU): their latents (rows of
// `latents`, on its device), proprio and tokens, moved to that device.
models::VideoState video_state_at(const VideoFrames& frames, const torch::Tensor& latents, const torch::Tensor& index);

// Quality at every horizon h: from the recorded frame f, apply actions f .. f + h - 1 through the
// model (one sample, fixed noise) and compare with the recorded frame f + h.
struct StreamQuality {
  std::map<int64_t, double> psnr, copy_psnr, ssim, copy_ssim;
};
struct OpenLoopQuality {
  std::vector<StreamQuality> streams;     // in the model's camera order
  std::map<int64_t, double> proprio_mse;  // per dimension, in units of the proprio std
  std::map<int64_t, double> copy_proprio_mse;
  int64_t windows = 0;
};

// `starts` are frame indices whose windows of max(horizons) steps stay inside their demo;
// `latents` are the model's encodings of every frame of `frames`.
OpenLoopQuality open_loop_quality(models::VideoWorldModel& model, const VideoFrames& frames,
                                  const torch::Tensor& latents, const std::vector<int64_t>& starts,
                                  const std::vector<int64_t>& horizons, uint64_t seed);

}  // namespace qwm
