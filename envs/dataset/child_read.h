#pragma once
// Reads that may crash or hang the library doing them, run in a child process with a time limit:
// libhdf5 1.10 overflows its heap or loops in H5HG_read on a corrupt global heap, which holds
// every variable-length string (masks, env_args, model_file), and no check before the call can
// rule that out (docs/reliability.md "HDF5's global heap").
#include <chrono>
#include <functional>
#include <string>
#include <vector>

namespace qwm::envs::dataset::detail {

// Runs `read` in a fork of this process and returns its strings. Throws std::runtime_error naming
// `what` when the child crashes (a signal), takes longer than `limit`, or throws (its message);
// `suspect` is what the message blames for a crash or a hang.
std::vector<std::string> read_strings_in_child(const std::function<std::vector<std::string>()>& read,
                                               const std::string& what,
                                               std::chrono::milliseconds limit = std::chrono::seconds(10),
                                               const std::string& suspect = "a corrupt global heap");

// Opens `path` in a child and visits every object header, attribute, dataset type and shape, and
// the values of the small datasets (1 MiB each, 64 MiB in all) there, so that a file whose metadata crashes or hangs libhdf5 1.10 (a use after free in
// H5O__msg_iterate_real on a damaged object header, found by fuzz_libero) is one line here, not a
// crash of this process (docs/reliability.md "HDF5's object headers"). HDF5 errors are left to the
// reader that follows.
void walk_metadata_in_child(const std::string& path);

}  // namespace qwm::envs::dataset::detail
