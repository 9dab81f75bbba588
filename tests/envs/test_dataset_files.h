#pragma once
// Files and tools the dataset tests share: per-process temporary paths, a python3 with h5py, and
// the interop scripts under tests/envs/.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

namespace qwm::envs::dataset::testing {

// Unique per process: several build trees may run these suites at the same time.
inline std::string temp_path(const std::string& name) {
  const std::string path = ::testing::TempDir() + "qwm_" + std::to_string(::getpid()) + "_" + name;
  std::remove(path.c_str());
  std::remove((path + ".partial").c_str());
  return path;
}

inline bool file_exists(const std::string& path) { return std::ifstream(path).good(); }

// The Debian python3 has h5py; a pyenv python3 earlier on PATH may not.
inline std::string python_with_h5py() {
  std::vector<std::string> candidates;
  if (const char* env = std::getenv("QWM_PYTHON")) candidates.emplace_back(env);
  candidates.insert(candidates.end(), {"/usr/bin/python3", "python3"});
  for (const auto& python : candidates) {
    if (std::system((python + " -c 'import h5py' > /dev/null 2>&1").c_str()) == 0) return python;
  }
  return "";
}

inline std::string script(const std::string& name) { return std::string(QWM_SOURCE_DIR) + "/tests/envs/" + name; }

}  // namespace qwm::envs::dataset::testing
