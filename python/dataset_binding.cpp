// qwm.open_dataset and qwm.load_transitions (docs/python.md, "Datasets"): Robomimic / LIBERO HDF5
// files through the project's readers (envs/dataset/hdf5_dataset.h, qwm/replay.h).
#include <pybind11/stl.h>

#include <memory>

#include "bindings.h"
#include "envs/dataset/libero_dataset.h"
#include "qwm/replay.h"
#include "tensors.h"

namespace qwm::python {

namespace {

using envs::dataset::DatasetReader;

py::dict arrays_dict(std::map<std::string, envs::dataset::Array> arrays) {
  py::dict out;
  for (auto& [key, array] : arrays) out[py::str(key)] = array_tensor(std::move(array));
  return out;
}

// One demo, every stored array: states, actions, rewards, dones, obs/<key>, next_obs/<key>.
py::dict demo_dict(const DatasetReader& reader, const std::string& name, bool obs) {
  envs::dataset::ReadOptions options;
  options.obs = options.next_obs = obs;
  auto demo = reader.read_demo(name, options);
  py::dict out;
  out["states"] = array_tensor(std::move(demo.states));
  out["actions"] = array_tensor(std::move(demo.actions));
  out["rewards"] = tensor_of(std::move(demo.rewards));
  out["dones"] = torch::tensor(demo.dones, torch::kInt64);
  out["obs"] = arrays_dict(std::move(demo.obs));
  out["next_obs"] = arrays_dict(std::move(demo.next_obs));
  out["model_file"] = demo.model_file;
  return out;
}

// load_robomimic_demos' transitions, as the trainer's offline store holds them.
py::dict transitions(const std::string& path, const std::vector<std::string>& obs_keys, const std::string& filter_key) {
  auto demos = load_robomimic_demos(path, filter_key, obs_keys);
  py::dict out;
  out["obs"] = demos.transitions.obs;
  out["actions"] = demos.transitions.actions;
  out["rewards"] = demos.transitions.rewards;
  out["next_obs"] = demos.transitions.next_obs;
  out["terminals"] = demos.transitions.terminals;
  out["episode_starts"] = torch::tensor(demos.episode_starts, torch::kInt64);
  out["episode_lengths"] = torch::tensor(demos.episode_lengths, torch::kInt64);
  out["demo_names"] = demos.demo_names;
  return out;
}

}  // namespace

void bind_datasets(py::module_& m) {
  m.def("load_transitions", &transitions, py::arg("path"), py::arg("obs_keys"), py::arg("filter_key") = "",
        "every transition of a Robomimic file (obs_keys concatenated) as the trainer reads them");
  py::class_<DatasetReader, std::unique_ptr<DatasetReader>>(m, "Dataset", "a Robomimic- or LIBERO-layout HDF5 file")
      .def_property_readonly("path", &DatasetReader::path)
      .def_property_readonly("demo_names", &DatasetReader::demo_names)
      .def_property_readonly("total", &DatasetReader::total)
      .def_property_readonly("env_args", &DatasetReader::env_args_json, "data.attrs['env_args'] (JSON text)")
      .def_property_readonly("filter_keys", &DatasetReader::filter_keys)
      .def_property_readonly("layout", [](const DatasetReader& r) {
        return std::string(envs::dataset::layout_name(envs::dataset::detect_layout(r)));
      })
      .def("filter", &DatasetReader::filter, py::arg("key"), "the demo names of mask/<key>")
      .def("read_demo", &demo_dict, py::arg("name"), py::arg("obs") = true);
  m.def("open_dataset", [](const std::string& path) { return std::make_unique<DatasetReader>(path); }, py::arg("path"));
}

}  // namespace qwm::python
