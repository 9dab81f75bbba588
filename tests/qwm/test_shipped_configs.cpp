// Every config under configs/ loads, alone and under its cpu profile, and the state configs build
// their agent: a renamed key or a typo in a shipped file fails here, not in a user's run.
#include <gtest/gtest.h>

#include <filesystem>

#include "qwm/agent.h"
#include "qwm/run_config.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

TEST(ShippedConfigs, EveryConfigLoadsAndBuildsItsAgent) {
  const fs::path root = fs::path(QWM_SOURCE_DIR) / "configs";
  int checked = 0;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (entry.path().extension() != ".yaml" || entry.path().parent_path().filename() == "profiles") continue;
    const std::string file = entry.path().string();
    SCOPED_TRACE(file);
    const bool pixels = file.find("-pixel/") != std::string::npos;
    const std::string profile = (root / "profiles" / (pixels ? "pixel-cpu.yaml" : "cpu.yaml")).string();
    for (const auto& files : {std::vector<std::string>{file}, std::vector<std::string>{file, profile}}) {
      RunConfig config;
      ASSERT_NO_THROW(config = load_run_config(files, {}));
      if (!pixels && config.task != "reach1d") {
        EXPECT_NO_THROW(make_agent(config, 19, 7));
      }
    }
    ++checked;
  }
  EXPECT_GE(checked, 40);
}

}  // namespace
}  // namespace qwm
