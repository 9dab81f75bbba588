// The checkpoint file of train-wm and train-vwm (qwm/run/training_checkpoint.h): what is written
// reads back, and a missing, damaged or mismatched file is one line naming the command.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "error_of.h"
#include "qwm/run/training_checkpoint.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

using qwm::test_util::error_of;

std::string checkpoint_path(const std::string& name) {
  const auto dir = fs::path(::testing::TempDir()) / "qwm_training_checkpoint" / name;
  fs::remove_all(dir);
  return (dir / "checkpoint.pt").string();  // its folder does not exist yet
}

TEST(TrainingCheckpoint, WhatIsWrittenReadsBack) {
  const auto path = checkpoint_path("round_trip");
  save_training_checkpoint(path, [](torch::serialize::OutputArchive& archive) {
    archive.write("magic", torch::tensor(int64_t{42}));
    archive.write("counters", torch::tensor({3, 4}, torch::kLong));
  });
  torch::Tensor magic, counters;
  read_training_checkpoint(path, "train-x", [&](torch::serialize::InputArchive& archive) {
    archive.read("magic", magic);
    archive.read("counters", counters);
  });
  EXPECT_TRUE(has_magic(magic, 42));
  EXPECT_FALSE(has_magic(magic, 43));
  EXPECT_FALSE(has_magic(counters, 3));  // not a single number
  EXPECT_EQ(counters[1].item<int64_t>(), 4);
}

TEST(TrainingCheckpoint, AMissingEntryOrFileIsOneLineNamingTheCommand) {
  const auto path = checkpoint_path("missing");
  const auto no_file = error_of([&] { read_training_checkpoint(path, "train-x", [](auto&) {}); });
  EXPECT_EQ(no_file, "'" + path + "' is missing, corrupt or not a train-x checkpoint");
  save_training_checkpoint(path, [](torch::serialize::OutputArchive& archive) { archive.write("a", torch::ones({1})); });
  const auto no_entry = error_of([&] {
    read_training_checkpoint(path, "train-x", [](torch::serialize::InputArchive& archive) {
      torch::Tensor b;
      archive.read("b", b);
    });
  });
  EXPECT_EQ(no_entry, "'" + path + "' is missing, corrupt or not a train-x checkpoint");
  std::ofstream(path, std::ios::trunc) << "not a zip";
  const auto damaged = error_of([&] { read_training_checkpoint(path, "train-x", [](auto&) {}); });
  EXPECT_EQ(damaged.rfind("train-x checkpoint ", 0), 0u) << damaged;
  EXPECT_EQ(damaged.find('\n'), std::string::npos) << damaged;
}

TEST(TrainingCheckpoint, AStateThatDoesNotFitIsOneLine) {
  const auto error = error_of([] {
    load_training_state("c.pt", "train-x", [] {
      auto small = torch::zeros({2});
      small.copy_(torch::zeros({3}));  // a shape mismatch, as a loaded parameter of another size
    });
  });
  EXPECT_EQ(error.rfind("train-x checkpoint 'c.pt' does not match these options: ", 0), 0u) << error;
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;
}

}  // namespace
}  // namespace qwm
