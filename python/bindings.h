#pragma once
// The parts of the module `qwm` (python/module.cpp; docs/python.md).
#include <torch/extension.h>

#include <memory>

#include "envs/env.h"

namespace qwm::python {

namespace py = pybind11;

// qwm.Env over one envs::Env (envs/env.h): the Gymnasium-shaped calls of docs/python.md, "Envs".
class PyEnv {
 public:
  explicit PyEnv(std::unique_ptr<envs::Env> env) : env_(std::move(env)) {}
  envs::Env& env() { return *env_; }
  const envs::Env& env() const { return *env_; }

 private:
  std::unique_ptr<envs::Env> env_;
};

void bind_envs(py::module_& m);      // python/env_binding.cpp
void bind_runs(py::module_& m);      // python/run_binding.cpp
void bind_datasets(py::module_& m);  // python/dataset_binding.cpp
void bind_search(py::module_& m);    // python/search_binding.cpp

}  // namespace qwm::python
