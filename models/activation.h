#pragma once
// Activation functions selectable by name in every options struct ("relu", "silu"/"swish", "gelu",
// "tanh", "mish").
#include <nlohmann/json_fwd.hpp>
#include <torch/types.h>

#include <string>

namespace qwm::models {

enum class Activation { ReLU, SiLU, GELU, Tanh, Mish };  // Mish: TD-MPC2's

// Case-insensitive; "swish" is an alias of "silu". Throws std::invalid_argument naming the bad
// value and the accepted names.
Activation parse_activation(const std::string& name);
// The canonical lower-case name ("relu", "silu", "gelu", "tanh", "mish"); parse_activation inverts it.
std::string activation_name(Activation activation);

// JSON as the canonical name string.
void to_json(nlohmann::json& json, const Activation& activation);
void from_json(const nlohmann::json& json, Activation& activation);

torch::Tensor apply_activation(const torch::Tensor& x, Activation activation);

}  // namespace qwm::models
