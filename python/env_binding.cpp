// qwm.make_env and qwm.Env (docs/python.md, "Envs"): the project's env factory (envs::make_env),
// with reset / step / render / state as Gymnasium and robosuite name them.
#include <fmt/format.h>
#include <pybind11/stl.h>

#include "bindings.h"
#include "envs/pixel_tasks.h"
#include "tensors.h"

namespace qwm::python {

namespace {

// The options of make_env; cameras None: a pixel task's own cameras, none for a state task.
std::unique_ptr<envs::Env> env_of(const std::string& task, int horizon, std::optional<std::vector<std::string>> cameras,
                                         int image_width, int image_height, bool reset_noise, bool dense_reward) {
  envs::EnvOptions options;
  options.horizon = horizon;
  options.cameras = cameras ? *cameras : envs::is_pixel_task(task) ? envs::pixel_task_cameras() : std::vector<std::string>{};
  options.image_width = image_width;
  options.image_height = image_height;
  options.reset_noise = reset_noise;
  options.dense_reward = dense_reward;
  return envs::make_env(task, options);
}

// Gymnasium's step: (obs, reward, terminated, truncated, info).
py::tuple step(PyEnv& self, py::handle action) {
  auto result = self.env().step(double_values(action, "action"));
  py::dict info;
  info["success"] = result.success;
  info["unstable"] = result.unstable;
  return py::make_tuple(observation_dict(std::move(result.obs)), result.reward, result.terminated, result.truncated, info);
}

py::dict observation_spec(const PyEnv& self) {
  py::dict spec;
  for (const auto& array : self.env().observation_spec()) spec[py::str(array.key)] = py::tuple(py::cast(array.shape));
  return spec;
}

}  // namespace

void bind_envs(py::module_& m) {
  m.def("env_names", &envs::env_names, "the tasks make_env knows");
  m.def(
      "make_env",
      [](const std::string& task, int horizon, std::optional<std::vector<std::string>> cameras, int image_width,
         int image_height, bool reset_noise, bool dense_reward) {
        return PyEnv(env_of(task, horizon, cameras, image_width, image_height, reset_noise, dense_reward));
      },
      py::arg("task"), py::arg("horizon") = 0, py::arg("cameras") = py::none(), py::arg("image_width") = 128,
      py::arg("image_height") = 128, py::arg("reset_noise") = true, py::arg("dense_reward") = false,
      "the env of a task (envs::make_env); horizon 0 = the task's own");
  py::class_<PyEnv>(m, "Env", "one task env (envs/env.h); one episode at a time")
      .def_property_readonly("name", [](const PyEnv& e) { return e.env().name(); })
      .def_property_readonly("action_dim", [](const PyEnv& e) { return e.env().action_dim(); })
      .def_property_readonly("horizon", [](const PyEnv& e) { return e.env().horizon(); })
      .def_property_readonly("steps_taken", [](const PyEnv& e) { return e.env().steps_taken(); })
      .def_property_readonly("success", [](const PyEnv& e) { return e.env().success(); })
      .def_property_readonly("instruction", [](const PyEnv& e) { return e.env().instruction(); })
      .def_property_readonly("pixel_cameras", [](const PyEnv& e) { return e.env().pixel_cameras(); })
      .def_property_readonly("observation_spec", &observation_spec, "key -> shape")
      .def("reset", [](PyEnv& e, uint64_t seed) { return observation_dict(e.env().reset(seed)); }, py::arg("seed"))
      .def("step", &step, py::arg("action"), "(obs, reward, terminated, truncated, info)")
      .def("observe", [](PyEnv& e) { return observation_dict(e.env().observe()); })
      .def("render", [](PyEnv& e, const std::string& camera, int width, int height) {
            return image_tensor(e.env().render(camera, width, height));
          }, py::arg("camera") = "agentview", py::arg("width") = 256, py::arg("height") = 256, "uint8 [H, W, 3]")
      .def("get_state", [](const PyEnv& e) { return tensor_of(e.env().get_state()); }, "[time, qpos, qvel] float64")
      .def("set_state", [](PyEnv& e, py::handle state) { e.env().set_state(double_values(state, "state")); },
           py::arg("state"))
      .def("get_hidden_state", [](const PyEnv& e) { return tensor_of(e.env().get_hidden_state()); })
      .def("set_hidden_state", [](PyEnv& e, py::handle hidden) {
            e.env().set_hidden_state(double_values(hidden, "hidden state"));
          }, py::arg("hidden"));
}

}  // namespace qwm::python
