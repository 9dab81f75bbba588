// models/atomic_file.h: a file is replaced whole or not at all, and a failed write says why.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <torch/serialize.h>
#include <torch/torch.h>

#include <unistd.h>

#include <csignal>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "models/atomic_file.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

std::string read_all(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

class AtomicFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("qwm_atomic_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  bool only_file_is(const std::string& name) const {
    int count = 0;
    for (const auto& entry : fs::directory_iterator(dir_)) count += entry.path().filename() == name ? 1 : 100;
    return count == 1;
  }
  fs::path dir_;
};

TEST_F(AtomicFileTest, ReplacesTheTargetAndLeavesNoTempFile) {
  const auto path = (dir_ / "a.txt").string();
  write_file_atomically(path, "first");
  write_file_atomically(path, "second");
  EXPECT_EQ(read_all(path), "second");
  EXPECT_TRUE(only_file_is("a.txt"));
}

TEST_F(AtomicFileTest, AFileNotCommittedLeavesTheTargetAsItWas) {
  const auto path = (dir_ / "a.txt").string();
  write_file_atomically(path, "kept");
  {
    AtomicFile file(path);
    file.write("lost", 4);
  }  // destroyed without commit, as when an exception unwinds through a writer
  EXPECT_EQ(read_all(path), "kept");
  EXPECT_TRUE(only_file_is("a.txt"));
}

TEST_F(AtomicFileTest, TheNextWriteRemovesTheTempFileOfAKilledWriterOnly) {
  const auto path = (dir_ / "a.txt").string();
  const auto dead = path + ".tmp.999999999";  // above any pid_max: no such process
  const auto alive = path + ".tmp." + std::to_string(::getppid());  // a writer still running
  std::ofstream(dead) << "half";
  std::ofstream(alive) << "busy";
  write_file_atomically(path, "whole");
  EXPECT_FALSE(fs::exists(dead));
  EXPECT_TRUE(fs::exists(alive));
  EXPECT_EQ(read_all(path), "whole");
}

TEST_F(AtomicFileTest, AFolderThatDoesNotExistIsAnErrorNamingTheFile) {
  const auto path = (dir_ / "missing" / "a.txt").string();
  try {
    write_file_atomically(path, "x");
    FAIL() << "no error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("No such file or directory"), std::string::npos) << e.what();
  }
}

TEST_F(AtomicFileTest, AWriteBeyondTheFileSizeLimitFailsAndKeepsThePreviousArchive) {
  const auto path = (dir_ / "archive.pt").string();
  {
    torch::serialize::OutputArchive small;
    small.write("x", torch::arange(4));
    save_archive_atomically(small, path);
  }
  const std::string before = read_all(path);
  torch::serialize::OutputArchive big;
  big.write("x", torch::zeros({1 << 18}));  // 1 MiB
  rlimit saved{};
  getrlimit(RLIMIT_FSIZE, &saved);
  const auto previous_handler = std::signal(SIGXFSZ, SIG_IGN);  // as the qwm program does
  rlimit limited = saved;
  limited.rlim_cur = 64 * 1024;
  setrlimit(RLIMIT_FSIZE, &limited);
  std::string message;
  try {
    save_archive_atomically(big, path);
  } catch (const std::runtime_error& e) {
    message = e.what();
  }
  setrlimit(RLIMIT_FSIZE, &saved);
  std::signal(SIGXFSZ, previous_handler);
  EXPECT_NE(message.find("File too large"), std::string::npos) << message;
  EXPECT_NE(message.find(path), std::string::npos) << message;
  EXPECT_EQ(read_all(path), before);
  EXPECT_TRUE(only_file_is("archive.pt"));
  torch::serialize::InputArchive in;
  in.load_from(path);  // still a readable archive
  torch::Tensor x;
  in.read("x", x);
  EXPECT_TRUE(x.equal(torch::arange(4)));
}

}  // namespace
}  // namespace qwm
