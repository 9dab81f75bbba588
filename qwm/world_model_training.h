#pragma once
// World-model pretraining (`qwm train-wm`, docs/models.md): a DynamicsModel
// fit to demonstration transitions with MSE (or Gaussian NLL), Adam, batch 256, on a split that
// holds out whole demos; reports 1-step and open-loop multi-step errors on both splits.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "models/dynamics_model.h"
#include "qwm/replay.h"

namespace qwm {

class ProcessGroup;  // qwm/distributed.h

struct WorldModelTrainingOptions {
  models::DynamicsModelOptions model;   // state_dim / action_dim are taken from the data
  int64_t steps = 100'000;
  int64_t batch = 256;
  double lr = 3e-4;
  double validation_fraction = 0.1;     // of the demos (at least one demo when there are two)
  int64_t eval_every = 5000;
  int64_t checkpoint_every = 5000;      // steps between training checkpoints (0: at the end only)
  std::vector<int64_t> horizons{1, 2, 4};
  uint64_t seed = 0;
  std::string device = "cpu";           // the model and the training rows (qwm/device.h)
  int64_t bucket_kb = 25600;            // several processes: gradient bucket size
};

// Open-loop error at horizon h: from s_t, apply a_t .. a_{t+h-1} through the model's mean
// prediction and compare with the recorded s_{t+h}; mean squared error per dimension in units of
// the dataset's state std (scale free). copy_mse is the same for the "nothing moves" guess s_t.
struct HorizonError {
  int64_t horizon = 1;
  double train_mse = 0, validation_mse = 0;
  double train_copy_mse = 0, validation_copy_mse = 0;
  int64_t train_windows = 0, validation_windows = 0;
};

struct WorldModelReport {
  int64_t train_demos = 0, validation_demos = 0;
  int64_t train_transitions = 0, validation_transitions = 0;
  double final_loss = 0;
  std::vector<HorizonError> errors;
  // Where this process's time went in the gradient steps of this invocation: all of them, and the
  // wait for the gradient all-reduces after backward (the part backward did not hide; 0 in one
  // process).
  double step_seconds = 0, all_reduce_seconds = 0;
  int world_size = 1;
  int64_t buckets = 0;  // gradient buckets (several processes)
};

using WorldModelProgress = std::function<void(int64_t step, double loss, const std::vector<HorizonError>& errors)>;

// Where a training stands: the model, the optimiser and the sampling generator, atomically
// rewritten at `path` every checkpoint_every steps and at the end ("" = no checkpoints). With
// `resume`, the training continues from `path` exactly as if it had not stopped.
struct WorldModelCheckpoint {
  std::string path;
  bool resume = false;
};

// Trains a fresh model (normalisation from the training split), or continues a checkpointed one.
// `progress` (may be empty) is called every eval_every steps and at the end.
//
// Data-parallel with a `group` of W processes (docs/distributed.md): every step draws one global
// batch of W x options.batch rows, the same on every rank; rank r computes the loss and gradients
// of its slice r, the gradients are averaged over the ranks, and every rank takes the same Adam
// step, so the result is the one-process training on a batch of W x options.batch. Only rank 0
// checkpoints, computes the open-loop errors and calls `progress`; every rank reads the
// checkpoint to resume.
models::DynamicsModel train_world_model(const DemoData& demos, const WorldModelTrainingOptions& options,
                                        WorldModelReport& report, const WorldModelProgress& progress = {},
                                        const WorldModelCheckpoint& checkpoint = {}, ProcessGroup* group = nullptr);

// The errors of `model` over the demos listed in `episodes` (indices into demos.episode_starts).
// Returns one entry per horizon with the train fields filled (the caller names the split).
std::vector<HorizonError> open_loop_errors(models::DynamicsModel& model, const DemoData& demos,
                                           const std::vector<int64_t>& episodes,
                                           const std::vector<int64_t>& horizons);

}  // namespace qwm
