#include "models/activation.h"

#include <torch/torch.h>

#include <algorithm>
#include <cctype>
#include <nlohmann/json.hpp>
#include <stdexcept>

namespace qwm::models {

Activation parse_activation(const std::string& name) {
  std::string lower = name;
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  if (lower == "relu") return Activation::ReLU;
  if (lower == "silu" || lower == "swish") return Activation::SiLU;
  if (lower == "gelu") return Activation::GELU;
  if (lower == "tanh") return Activation::Tanh;
  if (lower == "mish") return Activation::Mish;
  throw std::invalid_argument("unknown activation '" + name +
                              "' (use one of: relu, silu, swish, gelu, tanh, mish)");
}

std::string activation_name(Activation activation) {
  switch (activation) {
    case Activation::ReLU: return "relu";
    case Activation::SiLU: return "silu";
    case Activation::GELU: return "gelu";
    case Activation::Tanh: return "tanh";
    case Activation::Mish: return "mish";
  }
  throw std::invalid_argument("invalid Activation enum value");
}

void to_json(nlohmann::json& json, const Activation& activation) {
  json = activation_name(activation);
}

void from_json(const nlohmann::json& json, Activation& activation) {
  if (!json.is_string())
    throw std::invalid_argument("activation must be a string such as \"relu\", got " + json.dump());
  activation = parse_activation(json.get<std::string>());
}

torch::Tensor apply_activation(const torch::Tensor& x, Activation activation) {
  switch (activation) {
    case Activation::ReLU: return torch::relu(x);
    case Activation::SiLU: return torch::silu(x);
    case Activation::GELU: return torch::gelu(x);
    case Activation::Tanh: return torch::tanh(x);
    case Activation::Mish: return torch::mish(x);
  }
  throw std::invalid_argument("invalid Activation enum value");
}

}  // namespace qwm::models
