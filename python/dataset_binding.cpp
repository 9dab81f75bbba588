// qwm.open_dataset and qwm.load_transitions (docs/python.md, "Datasets"): Robomimic / LIBERO HDF5
// files through the project's readers (envs/dataset/hdf5_dataset.h, libero_dataset.h, qwm/replay.h).
#include <pybind11/stl.h>

#include <memory>

#include "bindings.h"
#include "envs/dataset/libero_dataset.h"
#include "qwm/replay.h"
#include "tensors.h"

namespace qwm::python {

namespace {

using envs::dataset::DatasetReader;
using envs::dataset::LiberoReader;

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

// One LIBERO demo as LiberoReader reads it: images upright, robot_states, init_state; no next_obs.
py::dict libero_demo_dict(const LiberoReader& reader, const std::string& name, bool obs) {
  envs::dataset::ReadOptions options;
  options.obs = obs;
  auto demo = reader.read_demo(name, options);
  py::dict out;
  out["states"] = array_tensor(std::move(demo.states));
  out["actions"] = array_tensor(std::move(demo.actions));
  out["robot_states"] = array_tensor(std::move(demo.robot_states));
  out["rewards"] = tensor_of(std::move(demo.rewards));
  out["dones"] = torch::tensor(demo.dones, torch::kInt64);
  out["obs"] = arrays_dict(std::move(demo.obs));
  out["init_state"] = tensor_of(std::move(demo.init_state));
  out["model_file"] = demo.model_file;
  return out;
}

// A Robomimic- or LIBERO-layout file; a LIBERO one's demos are read by LiberoReader.
class PyDataset {
 public:
  explicit PyDataset(const std::string& path) : reader_(path) {
    if (envs::dataset::detect_layout(reader_) == envs::dataset::Layout::Libero) libero_ = std::make_unique<LiberoReader>(path);
  }
  const DatasetReader& reader() const { return reader_; }
  std::string layout() const {
    return envs::dataset::layout_name(libero_ ? envs::dataset::Layout::Libero : envs::dataset::Layout::Robomimic);
  }
  std::string instruction() const { return libero_ ? libero_->instruction() : std::string(); }
  py::dict read_demo(const std::string& name, bool obs) const {
    return libero_ ? libero_demo_dict(*libero_, name, obs) : demo_dict(reader_, name, obs);
  }

 private:
  DatasetReader reader_;
  std::unique_ptr<LiberoReader> libero_;
};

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
  py::class_<PyDataset, std::unique_ptr<PyDataset>>(m, "Dataset", "a Robomimic- or LIBERO-layout HDF5 file")
      .def_property_readonly("path", [](const PyDataset& d) { return d.reader().path(); })
      .def_property_readonly("demo_names", [](const PyDataset& d) { return d.reader().demo_names(); })
      .def_property_readonly("total", [](const PyDataset& d) { return d.reader().total(); })
      .def_property_readonly("env_args", [](const PyDataset& d) { return d.reader().env_args_json(); },
                             "data.attrs['env_args'] (JSON text)")
      .def_property_readonly("filter_keys", [](const PyDataset& d) { return d.reader().filter_keys(); })
      .def_property_readonly("layout", &PyDataset::layout, "robomimic | libero")
      .def_property_readonly("instruction", &PyDataset::instruction, "a LIBERO file's language instruction")
      .def("filter", [](const PyDataset& d, const std::string& key) { return d.reader().filter(key); }, py::arg("key"),
           "the demo names of mask/<key>")
      .def("read_demo", &PyDataset::read_demo, py::arg("name"), py::arg("obs") = true);
  m.def("open_dataset", [](const std::string& path) { return std::make_unique<PyDataset>(path); }, py::arg("path"));
}

}  // namespace qwm::python
