#pragma once
// Writes an acting policy as a self-contained TorchScript module (`qwm export`): the weights are
// copied into a torch::jit::Module and its methods are TorchScript source mirroring the native
// modules op for op, so `torch::jit::load` (C++) and `torch.jit.load` (Python) run it with the
// native outputs and without QWM. LibTorch C++ cannot trace or script C++ modules; this writer
// is how the native networks get into TorchScript.
//
//   TorchScriptWriter writer("RlpdPolicy");
//   writer.add_mlp("actor", *actor_trunk);                      // def actor(self, x) -> Tensor
//   writer.add_method("def forward(self, obs: Tensor) -> Tensor:\n    return torch.tanh(self.actor(obs))\n");
//   writer.save("policy.pt", metadata);
#include <torch/script.h>

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "models/critic_ensemble.h"
#include "models/dynamics_model.h"
#include "models/flow_policy.h"
#include "models/mlp.h"
#include "models/pixel_encoder.h"
#include "models/stacked_mlp.h"

namespace qwm {

// How an exported critic reduces its ensemble's E values (TorchScriptWriter::CriticReduction).
enum class ExportedReduction { Mean, Min };

// What the QWM search runs on besides the policy (docs/training.md "Deploying QWM: the world
// model and the critic"): the frozen world model of world_model.path and the search's critic.
struct SearchModules {
  models::DynamicsModel world_model{nullptr};
  models::CriticEnsemble critic{nullptr};
  ExportedReduction reduction = ExportedReduction::Mean;
};

// Written as module attributes (policy.kind, policy.obs_keys, ...) so a user can check what they
// loaded and build its observation vector. With `search`, save() also writes the methods
// world_model(obs, action) and critic(obs, action); attribute search_methods names them ([] without).
struct ExportMetadata {
  std::string kind, task;
  std::vector<std::string> obs_keys;
  int64_t state_dim = 0, action_dim = 0;
  std::optional<SearchModules> search = std::nullopt;
};

class TorchScriptWriter {
 public:
  explicit TorchScriptWriter(const std::string& class_name);

  // A frozen copy of `value` (float32, CPU) as attribute `name`; returns "self.<name>".
  std::string add_tensor(const std::string& name, const torch::Tensor& value);
  // def <name>(self, x: Tensor) -> Tensor: the MLP on [..., in].
  void add_mlp(const std::string& name, models::MLPImpl& mlp);
  // def <name>(self, x: Tensor) -> Tensor: every member of the stacked MLP on x [B, in] ->
  // [E, B, out] (float32, as StackedMLP::forward).
  void add_stacked_mlp(const std::string& name, models::StackedMLPImpl& network);
  // def <name>(self, s: Tensor, a: Tensor) -> Tensor: the ensemble's mean (or min) Q of s [B, S],
  // a [B, A] -> [B].
  using CriticReduction = ExportedReduction;
  void add_critic(const std::string& name, models::CriticEnsembleImpl& critic, CriticReduction reduction);
  // def <name>(self, s: Tensor, a: Tensor) -> Tensor: the world model's mean next state s [B, S],
  // a [B, A] -> [B, S] (DynamicsModel::predict: normalised inputs, residual delta, member mean).
  void add_dynamics(const std::string& name, models::DynamicsModelImpl& model);
  // def <name>(self, s: Tensor, noise: Tensor) -> Tensor: Euler sampling of the flow policy from
  // noise [B, n, A] -> actions [B, n, A] (as FlowPolicy::sample_from_noise).
  void add_flow_sampler(const std::string& name, models::FlowPolicyImpl& flow);
  // def <name>(self, <camera>: Tensor..., proprio: Tensor, tokens: Tensor) -> Tensor: the
  // multi-camera encoder in eval mode (no augmentation) on uint8 HWC images -> features [B, F].
  // The camera arguments are named after encoder.options().cameras, in order.
  void add_pixel_encoder(const std::string& name, models::MultiCameraEncoderImpl& encoder);
  // A compiled TorchScript module as submodule `name` (self.<name> in the methods).
  void add_submodule(const std::string& name, const torch::jit::Module& module);
  // Any further TorchScript method source (one or more `def`s, 4-space indented bodies).
  void add_method(const std::string& source);

  // Compiles every method, adds the metadata and writes the archive atomically. Throws with the
  // TorchScript compiler's message if the generated source does not compile.
  void save(const std::string& path, const ExportMetadata& metadata);

 private:
  std::string linear(const std::string& prefix, const torch::nn::LinearImpl& layer, const std::string& x);
  // world_model and critic from `search`; returns their names (attribute search_methods).
  std::vector<std::string> add_search_methods(const SearchModules& search);

  torch::jit::Module module_;
  std::string source_;
};

// The policy "one flow sample": act_from_noise(obs [B, S], noise [B, A]) integrates `flow` from that
// noise, forward(obs) draws it with torch.randn (awr, qsm, qam).
void export_flow_policy(const std::string& class_name, models::FlowPolicyImpl& flow, const std::string& path,
                        const ExportMetadata& metadata);

// `qwm export`: the acting policy of a run's checkpoint `checkpoint` (latest, best or eval-N:
// qwm/run_folder.h), written to `out`; with world_model.path, also the world model and the search
// critic (ExportMetadata::search). Returns the names of those methods (attribute search_methods;
// empty without a world model).
std::vector<std::string> export_run(const std::string& run_dir, const std::string& out,
                                    const std::string& checkpoint = "latest");

}  // namespace qwm
