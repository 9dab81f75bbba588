// libFuzzer target: the Robomimic HDF5 demo reader. The input is written to a temp file and read
//   1. by qwm::load_robomimic_demos (qwm/replay.h), every demo and then the demos of mask/train,
//      with the state made of obs/robot0_eef_pos and obs/object (what the seeds hold);
//   2. by envs::dataset::DatasetReader (envs/dataset/hdf5_dataset.h), as `qwm info` and the
//      LIBERO reader use it: total, env_args, the filter keys, demo_info and read_demo of the
//      first demos, one row of their actions.
// Documented answer to bad input: std::runtime_error or std::invalid_argument (std::out_of_range
// too for read_rows). Seeds: corpus/fuzz_robomimic/, written by make_robomimic_seeds.py, and its
// seeds with variable-length strings in corpus_extra/fuzz_robomimic/: libhdf5 overflows its heap or
// hangs on some corruptions of those, which the child-process string reads contain
// (envs/dataset/child_read.h; docs/reliability.md "HDF5's global heap").
#include <torch/torch.h>

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "envs/dataset/hdf5_dataset.h"
#include "fuzz_hdf5.h"
#include "qwm/replay.h"

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  torch::set_num_threads(1);
  qwm::fuzz::init_hdf5();
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace dataset = qwm::envs::dataset;
  static const std::string path = qwm::fuzz::temp_path("demos.hdf5");
  qwm::fuzz::write_file(path, data, size);
  const std::vector<std::string> obs_keys{"robot0_eef_pos", "object"};

  for (const std::string filter_key : {"", "train"}) {
    qwm::fuzz::expect_documented<std::runtime_error, std::invalid_argument>(
        "load_robomimic_demos", [&] { qwm::load_robomimic_demos(path, filter_key, obs_keys); });
  }
  qwm::fuzz::expect_documented<std::runtime_error, std::invalid_argument, std::out_of_range>(
      "DatasetReader", [&] {
        const dataset::DatasetReader reader(path);
        reader.total();
        reader.env_args_json();
        for (const auto& key : reader.filter_keys()) reader.filter(key);
        const auto& names = reader.demo_names();
        for (size_t i = 0; i < std::min<size_t>(names.size(), 3); ++i) {
          reader.demo_info(names[i]);
          const auto demo = reader.read_demo(names[i]);
          if (demo.num_samples() > 0) reader.read_rows(names[i], "actions", 0, 1);
        }
      });
  qwm::fuzz::close_leaked_hdf5_objects("DatasetReader");
  return 0;
}
