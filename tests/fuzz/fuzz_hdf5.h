#pragma once
// Shared by the HDF5 fuzz targets (fuzz_robomimic, fuzz_libero): library settings and the check
// that a reader closed what it opened.
#include <H5Cpp.h>

#include <string>
#include <vector>

#include "fuzz_common.h"

namespace qwm::fuzz {

// No HDF5 free lists: freed memory goes back to the allocator at once, so that ASan sees a use
// after free and libFuzzer's leak check is not set off by memory HDF5 keeps for reuse.
inline void init_hdf5() { H5set_free_list_limits(0, 0, 0, 0, 0, 0); }

// Files, groups, datasets and attributes still open after a read: the reader left them open (a
// finding in strict mode). They are closed here so that the next input starts from a clean
// library state. (Datatypes are not counted: the C++ API holds its predefined types open.)
inline void close_leaked_hdf5_objects(const char* reader) {
  constexpr unsigned kinds = H5F_OBJ_FILE | H5F_OBJ_DATASET | H5F_OBJ_GROUP | H5F_OBJ_ATTR;
  const ssize_t open = H5Fget_obj_count(H5F_OBJ_ALL, kinds);
  if (open <= 0) return;
  if (strict()) finding(reader, std::to_string(open) + " HDF5 objects left open");
  std::vector<hid_t> ids(static_cast<size_t>(open));
  const ssize_t n = H5Fget_obj_ids(H5F_OBJ_ALL, kinds, ids.size(), ids.data());
  for (ssize_t i = 0; i < n; ++i)
    while (H5Iis_valid(ids[i]) > 0 && H5Idec_ref(ids[i]) > 0) {
    }
}

}  // namespace qwm::fuzz
