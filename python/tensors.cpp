#include "tensors.h"

#include <fmt/format.h>

#include <algorithm>
#include <memory>
#include <stdexcept>

namespace qwm::python {

namespace {

std::string shape_text(const torch::Tensor& t) { return fmt::format("[{}]", fmt::join(t.sizes(), ", ")); }

// A tensor over a vector's memory; the tensor's deleter frees the vector.
template <class T>
torch::Tensor owning_tensor(std::vector<T> values, std::vector<int64_t> shape, torch::ScalarType type) {
  if (shape.empty()) shape = {static_cast<int64_t>(values.size())};
  if (values.empty()) return torch::empty(shape, type);
  auto* owner = new std::vector<T>(std::move(values));
  return torch::from_blob(owner->data(), shape, [owner](void*) { delete owner; }, torch::TensorOptions(type));
}

}  // namespace

torch::Tensor to_tensor(py::handle value, const std::string& what) {
  if (THPVariable_Check(value.ptr())) return THPVariable_Unpack(value.ptr());
  try {
    auto torch_module = py::module_::import("torch");
    const bool sequence = py::isinstance<py::list>(value) || py::isinstance<py::tuple>(value);
    auto tensor = sequence ? torch_module.attr("as_tensor")(value, py::arg("dtype") = torch_module.attr("float64"))
                           : torch_module.attr("as_tensor")(value);
    return THPVariable_Unpack(tensor.ptr());
  } catch (const py::error_already_set&) {
    throw std::invalid_argument(fmt::format("{}: expected a tensor, an array or a list of numbers, got {}", what,
                                            py::str(py::type::handle_of(value).attr("__name__")).cast<std::string>()));
  }
}

torch::Tensor checked_values(py::handle value, const std::string& what, const std::vector<int64_t>& dims, bool finite) {
  auto t = to_tensor(value, what);
  if (std::find(dims.begin(), dims.end(), t.dim()) == dims.end())
    throw std::invalid_argument(fmt::format("{}: expected {} dimension(s), got shape {}", what, fmt::join(dims, " or "), shape_text(t)));
  if (t.layout() != torch::kStrided)
    throw std::invalid_argument(fmt::format("{}: expected a dense tensor, got layout {}", what, c10::str(t.layout())));
  if (!t.is_floating_point())
    throw std::invalid_argument(fmt::format("{}: expected floating-point values, got dtype {}", what, c10::toString(t.scalar_type())));
  t = t.to(torch::kCPU);
  if (finite && !torch::isfinite(t).all().item<bool>()) throw std::invalid_argument(fmt::format("{}: contains NaN or inf", what));
  return t;
}

std::vector<double> double_values(py::handle value, const std::string& what) {
  const auto t = checked_values(value, what, {1}).to(torch::kFloat64).contiguous();
  return {t.data_ptr<double>(), t.data_ptr<double>() + t.numel()};
}

torch::Tensor tensor_of(std::vector<double> values, std::vector<int64_t> shape) {
  return owning_tensor(std::move(values), std::move(shape), torch::kFloat64);
}

torch::Tensor tensor_of(std::vector<uint8_t> values, std::vector<int64_t> shape) {
  return owning_tensor(std::move(values), std::move(shape), torch::kUInt8);
}

torch::Tensor image_tensor(envs::Image image) {
  return tensor_of(std::move(image.pixels), {image.height, image.width, image.channels});
}

torch::Tensor array_tensor(envs::dataset::Array array) {
  const std::vector<int64_t> shape(array.shape.begin(), array.shape.end());
  return array.is_image() ? tensor_of(std::move(array.u8), shape) : tensor_of(std::move(array.f64), shape);
}

py::dict observation_dict(envs::Observation obs) {
  py::dict out;
  for (auto& [key, values] : obs.low_dim) out[py::str(key)] = tensor_of(std::move(values));
  for (auto& [key, image] : obs.images) out[py::str(key)] = image_tensor(std::move(image));
  if (!obs.instruction_tokens.empty()) out["instruction_tokens"] = torch::tensor(obs.instruction_tokens, torch::kInt64);
  return out;
}

envs::Observation observation_of(const py::dict& obs) {
  envs::Observation out;
  for (const auto& [key_handle, value] : obs) {
    const auto key = py::str(key_handle).cast<std::string>();
    if (key == "instruction_tokens") continue;
    const auto t = to_tensor(value, fmt::format("obs['{}']", key));
    if (t.dim() == 3) continue;  // an image
    out.low_dim.emplace_back(key, double_values(value, fmt::format("obs['{}']", key)));
  }
  return out;
}

}  // namespace qwm::python
