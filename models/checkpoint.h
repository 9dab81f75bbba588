#pragma once
// Model checkpoints: one file holding a JSON header (module kind, options, every parameter/buffer
// name, shape and dtype, payload size and checksum) and a torch pickle archive of the tensors
// (torch::pickle_save of a Dict[str, Tensor]; Python's torch.load reads that part). Layout:
//
//   QWMMODEL1\n                 magic line
//   <N>\n                       decimal byte length of the JSON header
//   <N bytes of JSON>\n
//   <payload_bytes of archive>  checked against the header's size and FNV-1a 64 checksum
//
// Loading checks the header first: wrong kind, a missing or extra tensor, a shape or dtype
// mismatch, a missing, truncated or corrupt file each give one std::runtime_error saying what
// differs (never a torch stack trace). Saving writes a temp file then renames it (atomic).
#include <nlohmann/json.hpp>
#include <torch/nn/module.h>

#include <cstdint>
#include <string>
#include <vector>

#include "models/critic_ensemble.h"
#include "models/dynamics_model.h"
#include "models/edit_policy.h"
#include "models/flow_policy.h"
#include "models/gaussian_actor.h"
#include "models/mlp.h"
#include "models/stacked_mlp.h"
#include "models/value_net.h"
#include "models/video_world_model.h"

namespace qwm::models {

struct TensorEntry {
  std::string name;
  std::vector<int64_t> shape;
  std::string dtype;   // e.g. "Float"
};

struct CheckpointHeader {
  int format_version = 1;
  std::string kind;                    // e.g. "DynamicsModel"
  nlohmann::json options;              // the module's options (to_json)
  std::vector<TensorEntry> tensors;    // parameters then buffers, in module order
  uint64_t payload_bytes = 0;          // size of the tensor archive that follows the header
  uint64_t payload_checksum = 0;       // FNV-1a 64 of the archive bytes ("payload_fnv1a64", hex)
};

// Writes every parameter and buffer of `module` (moved to CPU) with the header. Atomic.
void save_module(const torch::nn::Module& module, const std::string& path, const std::string& kind,
                 const nlohmann::json& options);
// Reads only the header (cheap). Throws std::runtime_error for a missing/corrupt file.
CheckpointHeader read_checkpoint_header(const std::string& path);
// Checks kind and every tensor name/shape/dtype against `module`, then copies the tensors into it
// (onto the module's device). Throws std::runtime_error listing what differs.
void load_module(torch::nn::Module& module, const std::string& path, const std::string& kind);

// Typed helpers: save with the module's own kind and options; load rebuilds the module from the
// header's options alone.
template <class Holder>
void save_model(const Holder& model, const std::string& path) {
  using Impl = typename Holder::ContainedType;
  save_module(*model, path, Impl::kKind, nlohmann::json(model->options()));
}

MLP load_mlp(const std::string& path);
StackedMLP load_stacked_mlp(const std::string& path);
CriticEnsemble load_critic_ensemble(const std::string& path);
GaussianActor load_gaussian_actor(const std::string& path);
FlowPolicy load_flow_policy(const std::string& path);
EditPolicy load_edit_policy(const std::string& path);
ValueNet load_value_net(const std::string& path);
DynamicsModel load_dynamics(const std::string& path);
VideoWorldModel load_video_world_model(const std::string& path);

}  // namespace qwm::models
