#pragma once
// Online training from pixels on the LIBERO tasks (`qwm train` with task: libero_<i>; docs/training.md
// "From pixels"): the same protocol as qwm/trainer.h (symmetric 50/50 batches of demos and online
// replay, UTD critic updates per env step, seeded evaluations, metrics.csv, checkpoints), with
// camera observations, a PixelReplayBuffer and a PixelAgent.
#include <string>
#include <vector>

#include "envs/env.h"
#include "models/pixel_encoder.h"
#include "qwm/pixel_replay.h"
#include "qwm/trainer.h"

namespace qwm {

// The agent's view of one env observation: the config's cameras [1, S, S, 3] uint8, the
// proprioception [1, P] (pixel.proprio_keys) and the instruction tokens [1, L]. Throws
// std::invalid_argument naming a missing key or an image of the wrong size.
models::PixelObservation pixel_observation(const envs::Observation& obs, const PixelConfig& pixel);
// Rows of several observations stacked into one batch.
models::PixelObservation stack_pixel_observations(const std::vector<models::PixelObservation>& rows);

// The replay layout of a run (cameras, size, proprio, action, tokens).
PixelReplaySpec pixel_replay_spec(const PixelConfig& pixel, int64_t proprio_dim, int64_t action_dim);

// The demos of a LIBERO-layout file for `task`, images resized to pixel.image_size. Throws
// std::invalid_argument for a state-task (Robomimic) file, a file of another task's instruction,
// or a missing key. `only` (non-empty): just those demos, by their position in the file, in that order.
std::vector<PixelDemo> load_libero_pixel_demos(const std::string& path, const std::string& task,
                                               const PixelConfig& pixel, const std::vector<int64_t>& only = {});

// The env of a pixel run: the task with its cameras at pixel.image_size.
std::unique_ptr<envs::Env> make_pixel_env(const RunConfig& config);

TrainSummary train_pixel(const RunConfig& config, const TrainOptions& options = {});

// `qwm export` of a pixel run: the encoder + policy of its checkpoint `checkpoint` (latest, best or
// eval-N: qwm/run_folder.h) as TorchScript (PixelAgent::export_policy). Metadata: obs_keys = the
// cameras, then the proprio keys, then "instruction_tokens" when the instruction is fed; state_dim =
// the proprio size.
void export_pixel_run(const std::string& run_dir, const std::string& out, const std::string& checkpoint = "latest");

}  // namespace qwm
