#pragma once
// E independent MLPs stored as stacked weights: weight_l [E, in, out], bias_l [E, 1, out] and, with
// layer_norm, a per-member LayerNorm (gain/shift [E, 1, out]). One baddbmm per layer evaluates all
// members at once. The building block of CriticEnsemble and of the ensemble DynamicsModel.
#include <nlohmann/json_fwd.hpp>
#include <torch/nn/cloneable.h>
#include <torch/nn/pimpl.h>

#include <c10/core/ScalarType.h>

#include <cstdint>
#include <mutex>
#include <vector>

#include "models/activation.h"
#include "models/mlp.h"

namespace qwm::models {

struct StackedMLPOptions {
  int64_t ensemble_size = 10;
  int64_t input_dim = 0;                            // required (> 0)
  std::vector<int64_t> hidden_sizes{256, 256, 256};
  int64_t output_dim = 1;
  bool layer_norm = true;
  Activation activation = Activation::ReLU;

  void validate() const;
  // The options of one member as a plain MLP.
  MLPOptions member_options() const;
};
void to_json(nlohmann::json& json, const StackedMLPOptions& options);
void from_json(const nlohmann::json& json, StackedMLPOptions& options);

class StackedMLPImpl : public torch::nn::Cloneable<StackedMLPImpl> {
 public:
  static constexpr const char* kKind = "StackedMLP";

  explicit StackedMLPImpl(StackedMLPOptions options);
  void reset() override;

  // x: [B, in] (every member sees the same batch) or [E, B, in] (member e sees x[e]).
  // Returns [E, B, out].
  torch::Tensor forward(const torch::Tensor& x);
  // Only the members listed in `members` (int64 indices, length M, repeats allowed):
  // x [B, in] or [M, B, in] -> [M, B, out]. Cheaper than forward() + index_select.
  torch::Tensor forward_members(const torch::Tensor& x, const torch::Tensor& members);

  // Mixed precision (docs/performance.md, "bfloat16 critic update"): with kBFloat16, every forward
  // that builds no autograd graph (forward, forward_members and forward_with_tape with grad mode
  // off) and backward() multiply bfloat16 copies of the weights with bfloat16 copies of the
  // activations (oneDNN's bf16 GEMM accumulates in float32); the bias, LayerNorm (its statistics
  // too), the activation, the output and every gradient stay float32, and so do the parameters
  // (checkpoints do not change). The copies are made at the first call after the weights changed:
  // writes through the parameters are noticed (their version counter or storage), writes through
  // storage that aliases them are not, so whoever writes that way calls weights_changed()
  // (CriticTrainer does after each optimiser step). With grad mode on, float32 as before.
  // kFloat32 (the default) is the float32 path unchanged.
  void set_compute_dtype(c10::ScalarType dtype);  // kFloat32 or kBFloat16
  c10::ScalarType compute_dtype() const { return compute_dtype_; }
  void weights_changed() const;

  // The activations that backward() needs, kept by forward_with_tape().
  struct Tape {
    torch::Tensor input;                         // [E, B, in] (a 2-D input expanded, not copied)
    std::vector<torch::Tensor> outputs;          // per hidden layer: after the activation
    std::vector<torch::Tensor> pre_norm, normalized, mean, rstd;  // per hidden layer, with layer_norm
    // bfloat16 only: the input of every layer in bfloat16 (the weight gradients' operand), and
    // the bfloat16 weights the forward used. With layer_norm on the CPU the elementwise work runs
    // fused row by row: then outputs are bf16 and pre_norm and mean stay empty.
    std::vector<torch::Tensor> low_inputs, low_weights;
  };
  // forward() that also fills `tape`, without building an autograd graph.
  torch::Tensor forward_with_tape(const torch::Tensor& x, Tape& tape) const;
  // The hand-written backward of forward_with_tape (ReLU only, see has_manual_backward): given
  // d loss / d output [E, B, out], writes d loss / d parameter into `gradients`, one tensor per
  // entry of parameters() in its order and shape (views into a flat buffer are fine). The same
  // kernels autograd runs (bmm, layer-norm backward, threshold backward), less its bookkeeping.
  void backward(const Tape& tape, const torch::Tensor& output_gradient,
                const std::vector<torch::Tensor>& gradients) const;
  bool has_manual_backward() const { return options_.activation == Activation::ReLU; }

  // Copies of member e as a plain MLP / overwrite member e from an MLP of member_options() shape.
  MLP member(int64_t e) const;
  void set_member(int64_t e, const MLP& mlp);

  const StackedMLPOptions& options() const { return options_; }
  int64_t ensemble_size() const { return options_.ensemble_size; }

 private:
  torch::Tensor run(torch::Tensor x, const std::vector<torch::Tensor>& weights,
                    const std::vector<torch::Tensor>& biases,
                    const std::vector<torch::Tensor>& gains,
                    const std::vector<torch::Tensor>& shifts,
                    const std::vector<torch::Tensor>& low_weights) const;
  // The bfloat16 copies of weights_ (remade where stale); empty unless compute_dtype() is bf16
  // and grad mode is off.
  std::vector<torch::Tensor> low_precision_weights() const;

  // The bf16 weight copies with what they were made from. A copy of the module (clone()) starts
  // with none: its parameters are others.
  struct LowPrecisionCache {
    LowPrecisionCache() = default;
    LowPrecisionCache(const LowPrecisionCache&) {}
    LowPrecisionCache& operator=(const LowPrecisionCache&) {
      std::lock_guard<std::mutex> lock(mutex);
      copies.clear();
      return *this;
    }
    struct Copy {
      torch::Tensor source;  // the weight as it was (keeps its storage, so the address stays unique)
      const void* data = nullptr;
      int64_t version = 0;
      torch::Tensor low;     // bf16
    };
    std::mutex mutex;        // forwards of one module on several threads
    std::vector<Copy> copies;
    bool stale = true;
  };

  StackedMLPOptions options_;
  c10::ScalarType compute_dtype_ = c10::ScalarType::Float;
  mutable LowPrecisionCache low_precision_;
  std::vector<torch::Tensor> weights_, biases_;   // per layer, hidden layers then output
  std::vector<torch::Tensor> gains_, shifts_;     // per hidden layer when layer_norm
  // Where each of the above sits in parameters() order (backward's `gradients`).
  std::vector<size_t> weight_index_, bias_index_, gain_index_, shift_index_;
};
TORCH_MODULE(StackedMLP);

}  // namespace qwm::models
