#pragma once
// The module's boundary (docs/python.md, "Tensors" and "Errors"): Python values in, checked here
// so that a bad one is a ValueError of one line; the project's values out as torch tensors that
// own the memory they were made in (moved, not copied).
#include <torch/extension.h>

#include <cstdint>
#include <string>
#include <vector>

#include "envs/dataset/hdf5_dataset.h"
#include "envs/env.h"

namespace qwm::python {

namespace py = pybind11;

// A torch.Tensor as it is; a list or tuple as float64; anything else through torch.as_tensor (a
// numpy array shares its memory). std::invalid_argument naming `what` for no array of numbers.
torch::Tensor to_tensor(py::handle value, const std::string& what);
// to_tensor, checked: one of `dims` dimensions, dense, floating-point, every value finite (unless
// `finite` is false); on the CPU.
torch::Tensor checked_values(py::handle value, const std::string& what, const std::vector<int64_t>& dims,
                             bool finite = true);
// A checked 1-D value as float64 numbers (what the envs take).
std::vector<double> double_values(py::handle value, const std::string& what);

// Tensors over the memory of values the project made (no copy).
torch::Tensor tensor_of(std::vector<double> values, std::vector<int64_t> shape = {});
torch::Tensor tensor_of(std::vector<uint8_t> values, std::vector<int64_t> shape);
torch::Tensor image_tensor(envs::Image image);  // uint8 [H, W, C]
torch::Tensor array_tensor(envs::dataset::Array array);  // float64 or uint8, the array's shape

// An observation as robosuite's dict: low-dim keys -> float64 [n], images -> uint8 [H, W, 3], and
// a pixel task's "instruction_tokens" -> int64 [n].
py::dict observation_dict(envs::Observation obs);
// The low-dim entries of such a dict (every entry but images and instruction_tokens), checked.
envs::Observation observation_of(const py::dict& obs);

}  // namespace qwm::python
