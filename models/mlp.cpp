#include "models/mlp.h"

#include <torch/torch.h>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"

namespace qwm::models {

void MLPOptions::validate() const {
  detail::require_positive(input_dim, "MLPOptions.input_dim");
  detail::require_positive_sizes(hidden_sizes, "MLPOptions.hidden_sizes");
  detail::require_positive(output_dim, "MLPOptions.output_dim");
}

void to_json(nlohmann::json& json, const MLPOptions& o) {
  json = {{"input_dim", o.input_dim},   {"hidden_sizes", o.hidden_sizes},
          {"output_dim", o.output_dim}, {"layer_norm", o.layer_norm},
          {"activation", o.activation}};
}

void from_json(const nlohmann::json& json, MLPOptions& o) {
  const std::string what = "MLPOptions";
  detail::check_known_keys(json, {"input_dim", "hidden_sizes", "output_dim", "layer_norm",
                                  "activation"}, what);
  detail::read_key(json, "input_dim", o.input_dim, what);
  detail::read_key(json, "hidden_sizes", o.hidden_sizes, what);
  detail::read_key(json, "output_dim", o.output_dim, what);
  detail::read_key(json, "layer_norm", o.layer_norm, what);
  detail::read_key(json, "activation", o.activation, what);
  o.validate();
}

MLPImpl::MLPImpl(MLPOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void MLPImpl::reset() {
  linears_.clear();
  norms_.clear();
  int64_t in = options_.input_dim;
  for (size_t i = 0; i < options_.hidden_sizes.size(); ++i) {
    const int64_t out = options_.hidden_sizes[i];
    linears_.push_back(register_module("linear" + std::to_string(i), torch::nn::Linear(in, out)));
    if (options_.layer_norm)
      norms_.push_back(register_module("norm" + std::to_string(i),
                                       torch::nn::LayerNorm(torch::nn::LayerNormOptions({out}))));
    in = out;
  }
  linears_.push_back(register_module("linear" + std::to_string(options_.hidden_sizes.size()),
                                     torch::nn::Linear(in, options_.output_dim)));
}

torch::Tensor MLPImpl::forward(const torch::Tensor& x) {
  detail::require_last_dim(x, options_.input_dim, "MLP input");
  torch::Tensor h = x;
  for (size_t i = 0; i + 1 < linears_.size(); ++i) {
    h = linears_[i]->forward(h);
    if (options_.layer_norm) h = norms_[i]->forward(h);
    h = apply_activation(h, options_.activation);
  }
  return linears_.back()->forward(h);
}

}  // namespace qwm::models
