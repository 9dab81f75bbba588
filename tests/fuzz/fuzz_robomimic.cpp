// libFuzzer target: the Robomimic HDF5 demo reader. The input is written to a temp file and read
//   1. by qwm::load_robomimic_demos (qwm/replay.h), every demo and then the demos of mask/train,
//      with the state made of obs/robot0_eef_pos and obs/object (what the seeds hold);
//   2. by envs::dataset::DatasetReader (envs/dataset/hdf5_dataset.h), as `qwm info` and the
//      LIBERO reader use it: total, env_args, the filter keys, demo_info and read_demo of the
//      first demos, one row of their actions.
// Documented answer to bad input: std::runtime_error or std::invalid_argument (std::out_of_range
// too for read_rows). Seeds: corpus/fuzz_robomimic/, written by make_robomimic_seeds.py; its
// seed with variable-length mask strings is in corpus_extra/fuzz_robomimic/, for campaigns by hand
// only: libhdf5 overflows its heap on some corruptions of such strings (tests/fuzz/crashes/).
#include <H5Cpp.h>
#include <torch/torch.h>

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "envs/dataset/hdf5_dataset.h"
#include "fuzz_common.h"
#include "qwm/replay.h"

namespace {

// Files, groups, datasets and attributes still open after a read: the reader left them open (a
// finding in strict mode). They are closed here so that the next input starts from a clean
// library state. (Datatypes are not counted: the C++ API holds its predefined types open.)
void close_leaked_hdf5_objects() {
  constexpr unsigned kinds = H5F_OBJ_FILE | H5F_OBJ_DATASET | H5F_OBJ_GROUP | H5F_OBJ_ATTR;
  const ssize_t open = H5Fget_obj_count(H5F_OBJ_ALL, kinds);
  if (open <= 0) return;
  if (qwm::fuzz::strict())
    qwm::fuzz::finding("DatasetReader", std::to_string(open) + " HDF5 objects left open");
  std::vector<hid_t> ids(static_cast<size_t>(open));
  const ssize_t n = H5Fget_obj_ids(H5F_OBJ_ALL, kinds, ids.size(), ids.data());
  for (ssize_t i = 0; i < n; ++i)
    while (H5Iis_valid(ids[i]) > 0 && H5Idec_ref(ids[i]) > 0) {
    }
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  torch::set_num_threads(1);
  // No HDF5 free lists: freed memory goes back to the allocator at once, so that ASan sees a use
  // after free and libFuzzer's leak check is not set off by memory HDF5 keeps for reuse.
  H5set_free_list_limits(0, 0, 0, 0, 0, 0);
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
  close_leaked_hdf5_objects();
  return 0;
}
