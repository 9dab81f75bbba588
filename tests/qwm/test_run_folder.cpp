// The run folder's checkpoint: its header round-trips, every load checks the kind of run, and a
// body that does not fit gives a one-line error.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "qwm/run_folder.h"
#include "error_of.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

std::string fresh_dir(const std::string& name) {
  const auto dir = fs::path(::testing::TempDir()) / "qwm_run_folder" / name;
  fs::remove_all(dir);
  return dir.string();
}

using qwm::test_util::error_of;

TEST(RunFolder, AResumeMayNotChangeWhatTheCheckpointWasMadeWith) {
  const auto dir = fresh_dir("resume_overrides");
  RunConfig config;
  start_run_folder(dir, config);
  save_run_checkpoint(dir, RunKind::State, {}, config, [](torch::serialize::OutputArchive&) {});
  EXPECT_EQ(load_run_config_for_resume(dir, {"train.env_steps=5", "search.at=eval"}).train.env_steps, 5);
  EXPECT_EQ(load_run_config_for_resume(dir, {"task=lift"}).task, "lift");  // unchanged: fine
  for (const char* key : {"task", "agent", "replay.obs_keys", "critic"}) {
    const std::string override = std::string(key) + (std::string(key) == "task"              ? "=can"
                                                     : std::string(key) == "agent"           ? "=expo"
                                                     : std::string(key) == "replay.obs_keys" ? "=[object]"
                                                                                             : ".hidden_sizes=[8]");
    const auto error = error_of([&] { load_run_config_for_resume(dir, {override}); });
    EXPECT_NE(error.find("changes '" + std::string(key) + "'"), std::string::npos) << override << ": " << error;
  }
}

TEST(RunFolder, ARunThatFailsBeforeItsFirstCheckpointLeavesNothing) {
  const auto dir = fresh_dir("unstarted");
  {
    start_run_folder(dir, RunConfig{});
    UnstartedRunCleanup cleanup(dir);
  }
  EXPECT_FALSE(fs::exists(dir));
  {
    start_run_folder(dir, RunConfig{});
    UnstartedRunCleanup cleanup(dir);
    save_run_checkpoint(dir, RunKind::State, {}, RunConfig{}, [](torch::serialize::OutputArchive&) {});
  }
  EXPECT_TRUE(fs::exists(fs::path(dir) / "config.yaml"));  // a started run keeps everything
}

TEST(RunFolder, ARunNameMustBeAFolderName) {
  for (const char* name : {"name=../elsewhere", "name=a/b", "name=.."}) {
    const auto error = error_of([&] { load_run_config({}, {name}); });
    EXPECT_NE(error.find("must be a folder name"), std::string::npos) << name << ": " << error;
  }
}

TEST(RunCheckpoint, HeaderAndBodyRoundTrip) {
  const auto dir = fresh_dir("round_trip");
  save_run_checkpoint(dir, RunKind::Pixel, {120, 40, 3, {1.0, 0.0}}, RunConfig{},
                      [](torch::serialize::OutputArchive& archive) { archive.write("body/x", torch::arange(4)); });
  torch::Tensor x;
  const auto counters = load_run_checkpoint(dir, RunKind::Pixel, [&](torch::serialize::InputArchive& archive) {
    archive.read("body/x", x);
  });
  EXPECT_EQ(counters.env_steps, 120);
  EXPECT_EQ(counters.updates, 40);
  EXPECT_EQ(counters.episodes, 3);
  EXPECT_EQ(counters.recent_success, (std::vector<double>{1.0, 0.0}));
  EXPECT_TRUE(torch::equal(x, torch::arange(4)));
  EXPECT_FALSE(fs::exists(run_checkpoint_path(dir) + ".tmp"));  // written atomically, temp renamed
}

TEST(RunCheckpoint, EveryLoadChecksTheKindOfRun) {
  const auto dir = fresh_dir("kind");
  save_run_checkpoint(dir, RunKind::Pixel, {}, RunConfig{}, [](torch::serialize::OutputArchive&) {});
  const auto error = error_of([&] { load_run_checkpoint(dir, RunKind::State, [](torch::serialize::InputArchive&) {}); });
  EXPECT_NE(error.find("is a pixel-run checkpoint, not a state-run one"), std::string::npos) << error;
}

TEST(RunCheckpoint, BadCheckpointsGiveOneLineErrors) {
  const auto dir = fresh_dir("bad");
  auto no_body = [](torch::serialize::InputArchive&) {};
  EXPECT_NE(error_of([&] { load_run_checkpoint(dir, RunKind::State, no_body); }).find("no checkpoint yet"),
            std::string::npos);

  save_run_checkpoint(dir, RunKind::State, {}, RunConfig{}, [](torch::serialize::OutputArchive&) {});
  const auto mismatch = error_of([&] {
    load_run_checkpoint(dir, RunKind::State, [](torch::serialize::InputArchive& archive) {
      torch::Tensor absent;
      archive.read("body/absent", absent);
    });
  });
  EXPECT_NE(mismatch.find("does not match this run's config"), std::string::npos) << mismatch;

  torch::serialize::OutputArchive headless;  // a torch archive, but not a run checkpoint
  headless.write("x", torch::ones(1));
  headless.save_to(run_checkpoint_path(dir));
  EXPECT_NE(error_of([&] { load_run_checkpoint(dir, RunKind::State, no_body); }).find("no run header"),
            std::string::npos);

  std::ofstream(run_checkpoint_path(dir), std::ios::trunc) << "not a checkpoint";
  EXPECT_NE(error_of([&] { load_run_checkpoint(dir, RunKind::State, no_body); }).find("corrupt"), std::string::npos);
}

}  // namespace
}  // namespace qwm
