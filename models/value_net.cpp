#include "models/value_net.h"

#include <torch/torch.h>

#include "models/detail/json_options.h"
#include "models/detail/shapes.h"
#include "models/detail/validate.h"

namespace qwm::models {

void ValueNetOptions::validate() const {
  detail::require_positive(state_dim, "ValueNetOptions.state_dim");
  detail::require_positive_sizes(hidden_sizes, "ValueNetOptions.hidden_sizes");
}

void to_json(nlohmann::json& json, const ValueNetOptions& o) {
  json = {{"state_dim", o.state_dim},
          {"hidden_sizes", o.hidden_sizes},
          {"layer_norm", o.layer_norm},
          {"activation", o.activation}};
}

void from_json(const nlohmann::json& json, ValueNetOptions& o) {
  const std::string what = "ValueNetOptions";
  detail::check_known_keys(json, {"state_dim", "hidden_sizes", "layer_norm", "activation"}, what);
  detail::read_key(json, "state_dim", o.state_dim, what);
  detail::read_key(json, "hidden_sizes", o.hidden_sizes, what);
  detail::read_key(json, "layer_norm", o.layer_norm, what);
  detail::read_key(json, "activation", o.activation, what);
  o.validate();
}

ValueNetImpl::ValueNetImpl(ValueNetOptions options) : options_(std::move(options)) {
  options_.validate();
  reset();
}

void ValueNetImpl::reset() {
  MLPOptions net;
  net.input_dim = options_.state_dim;
  net.hidden_sizes = options_.hidden_sizes;
  net.output_dim = 1;
  net.layer_norm = options_.layer_norm;
  net.activation = options_.activation;
  net_ = register_module("net", MLP(net));
}

torch::Tensor ValueNetImpl::forward(const torch::Tensor& s) {
  detail::require_last_dim(s, options_.state_dim, "ValueNet state");
  return net_->forward(s).squeeze(-1);
}

}  // namespace qwm::models
