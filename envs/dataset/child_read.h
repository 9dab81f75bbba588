#pragma once
// A read that may crash or hang the library doing it, run in a child process with a time limit:
// libhdf5 1.10 overflows its heap or loops in H5HG_read on a corrupt global heap, which holds
// every variable-length string (masks, env_args, model_file), and no check before the call can
// rule that out (docs/reliability.md "HDF5's global heap").
#include <chrono>
#include <functional>
#include <string>
#include <vector>

namespace qwm::envs::dataset::detail {

// Runs `read` in a fork of this process and returns its strings. Throws std::runtime_error naming
// `what` when the child crashes (a signal), takes longer than `limit`, or throws (its message).
std::vector<std::string> read_strings_in_child(const std::function<std::vector<std::string>()>& read,
                                               const std::string& what,
                                               std::chrono::milliseconds limit = std::chrono::seconds(10));

}  // namespace qwm::envs::dataset::detail
