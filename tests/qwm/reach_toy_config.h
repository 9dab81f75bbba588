#pragma once
// The reach1d toy's run config (configs/reach1d/rlpd.yaml) for a training test: run `name` in a
// fresh folder under the test temp dir, no progress line.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "qwm/run_config.h"

namespace qwm {

inline RunConfig reach_toy_config(const std::string& name, const std::string& runs_folder) {
  auto config = load_run_config({std::string(QWM_SOURCE_DIR) + "/configs/reach1d/rlpd.yaml"}, {});
  config.name = name;
  config.runs_dir = ::testing::TempDir() + runs_folder;
  config.train.progress = false;
  std::filesystem::remove_all(std::filesystem::path(config.runs_dir) / name);
  return config;
}

}  // namespace qwm
