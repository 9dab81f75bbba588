#pragma once
// What `qwm train-vwm` leaves in its folder besides the model (docs/models.md, "Video world
// model"): report.json, predictions.png and rollout.mp4.
#include <nlohmann/json_fwd.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "qwm/video_world_model_training.h"

namespace qwm {

// "agentview_rgb" -> "agentview", "eye_in_hand_rgb" -> "eye_in_hand" (the report's stream names).
std::string stream_name(const std::string& camera);

// {"streams": {"<stream>": {"psnr": {"1": x, ...}, "copy_psnr", "ssim", "copy_ssim"}, ...},
//  "proprio_mse": {...}, "copy_proprio_mse": {...}, "steps", "autoencoder_steps", "seconds",
//  "reconstruction_psnr": {"<stream>": x}, "train_demos", "validation_demos", "windows"}.
nlohmann::json video_report_json(const VideoTrainingReport& report, const std::vector<std::string>& cameras);

// Rows of current | true next | `samples` predicted next frames, every stream side by side, for
// the held-out frames `starts` (PNG, frames shown at 2x when they are 64 px or smaller).
void write_prediction_picture(models::VideoWorldModel& model, const VideoFrames& frames, const torch::Tensor& latents,
                              const std::vector<int64_t>& starts, int64_t samples, uint64_t seed,
                              const std::string& path);

// The open-loop rollout of demo `demo` from its first frame with the demo's actions, beside the
// recorded frames (truth | prediction per stream), 20 fps MP4. At most `max_steps` steps.
void write_rollout_video(models::VideoWorldModel& model, const VideoFrames& frames, const torch::Tensor& latents,
                         int64_t demo, int64_t max_steps, uint64_t seed, const std::string& path);

}  // namespace qwm
