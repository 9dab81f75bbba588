#pragma once
// An ensemble of E Q-networks Q_e(s, a) as stacked weights (one baddbmm per layer, never a loop
// over modules). Paper defaults: E = 10, hidden (256, 256, 256) (EXPO; RLPD uses (256, 256)),
// LayerNorm after every hidden Linear, ReLU.
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/pimpl.h>

#include <cstdint>
#include <vector>

#include "models/activation.h"
#include "models/mlp.h"
#include "models/module_utils.h"
#include "models/random.h"
#include "models/stacked_mlp.h"

namespace qwm::models {

struct CriticEnsembleOptions {
  int64_t state_dim = 0;    // required (> 0)
  int64_t action_dim = 0;   // required (> 0)
  int64_t ensemble_size = 10;
  std::vector<int64_t> hidden_sizes{256, 256, 256};
  bool layer_norm = true;
  Activation activation = Activation::ReLU;

  void validate() const;
  StackedMLPOptions stacked_options() const;   // input_dim = state_dim + action_dim, output 1
};
void to_json(nlohmann::json& json, const CriticEnsembleOptions& options);
void from_json(const nlohmann::json& json, CriticEnsembleOptions& options);

class CriticEnsemble;

class CriticEnsembleImpl : public torch::nn::Cloneable<CriticEnsembleImpl> {
 public:
  static constexpr const char* kKind = "CriticEnsemble";

  explicit CriticEnsembleImpl(CriticEnsembleOptions options);
  void reset() override;

  // s [B, S], a [B, A] -> Q [E, B]. Also accepts s [E, B, S], a [E, B, A] (member e scores its own
  // batch e), or a mix of the two (the 2-D one is shared by every member).
  torch::Tensor forward(const torch::Tensor& s, const torch::Tensor& a);
  // Q of the listed members only: members int64 [M] -> [M, B].
  torch::Tensor forward_members(const torch::Tensor& s, const torch::Tensor& a,
                                const torch::Tensor& members);
  // Mean over the E members: [B] (the actor / edit-policy objective).
  torch::Tensor mean(const torch::Tensor& s, const torch::Tensor& a);
  // Min over a fresh random subset of k distinct members (the TD target uses k = 2): [B]. Only the
  // k chosen members are evaluated.
  torch::Tensor min_of_random_subset(const torch::Tensor& s, const torch::Tensor& a, int64_t k,
                                     const OptionalGenerator& generator = c10::nullopt);

  // A deep copy (fresh storage) with requires_grad off on every parameter: the target network.
  CriticEnsemble clone_target() const;

  // Member e as a plain MLP (input [s, a]) and back: for tests and the loop baseline.
  MLP member(int64_t e) const;
  void set_member(int64_t e, const MLP& mlp);

  const CriticEnsembleOptions& options() const { return options_; }
  int64_t ensemble_size() const { return options_.ensemble_size; }
  StackedMLP& network() { return network_; }

 private:
  torch::Tensor joined_input(const torch::Tensor& s, const torch::Tensor& a) const;

  CriticEnsembleOptions options_;
  StackedMLP network_{nullptr};
};
TORCH_MODULE(CriticEnsemble);

// Overloads of polyak_update for readability at call sites: target = (1 - tau) target + tau online.
inline void polyak_update(CriticEnsemble& target, const CriticEnsemble& online, double tau) {
  polyak_update(*target, *online, tau);
}

}  // namespace qwm::models
