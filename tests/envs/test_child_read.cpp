// read_strings_in_child (envs/dataset/child_read.h): a read that crashes or hangs the library
// doing it ends as a one-line error naming what was read, and the process goes on; the libhdf5
// global-heap reproducers of tests/fuzz/crashes/ are refused that way (docs/reliability.md).
#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <string>
#include <thread>

#include "envs/dataset/child_read.h"
#include "envs/dataset/hdf5_dataset.h"
#include "envs/dataset/libero_dataset.h"

namespace qwm::envs::dataset {
namespace {

using detail::read_strings_in_child;

std::string error_of(const std::function<std::vector<std::string>()>& read, std::chrono::milliseconds limit) {
  try {
    read_strings_in_child(read, "attribute 'env_args'", limit);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(ChildRead, ReturnsTheStringsTheChildRead) {
  const std::string big(200000, 'x');  // more than a pipe holds at once
  const auto strings = read_strings_in_child([&] { return std::vector<std::string>{"demo_0", "", big}; }, "mask/train");
  EXPECT_EQ(strings, (std::vector<std::string>{"demo_0", "", big}));
  EXPECT_TRUE(read_strings_in_child([] { return std::vector<std::string>{}; }, "mask/none").empty());
}

TEST(ChildRead, ACrashAHangAndAnErrorAreOneLineErrors) {
  const auto crashed = error_of([]() -> std::vector<std::string> { std::raise(SIGSEGV); return {}; },
                                std::chrono::seconds(30));
  EXPECT_EQ(crashed, "attribute 'env_args': libhdf5 crashed reading it (signal 11; a corrupt global heap?)");
  const auto hung = error_of([]() -> std::vector<std::string> {
    std::this_thread::sleep_for(std::chrono::seconds(60));
    return {};
  }, std::chrono::milliseconds(200));
  EXPECT_EQ(hung, "attribute 'env_args': libhdf5 did not finish reading it in 200 ms (a corrupt global heap?)");
  const auto failed = error_of([]() -> std::vector<std::string> { throw std::runtime_error("not a string"); },
                               std::chrono::seconds(30));
  EXPECT_EQ(failed, "not a string");
}

// The reproducers overflow libhdf5's heap (a segfault without a sanitizer) or loop in H5HG_read
// when their variable-length strings (mask/train, env_args) are read in process; here every one
// ends in a one-line exception, and the process goes on.
std::string errors_of_reading(const std::string& path) {
  std::string errors;
  auto attempt = [&](const std::function<void()>& read) {
    try {
      read();
    } catch (const std::exception& e) {
      errors += std::string(e.what()) + "\n";
    }
  };
  attempt([&] {
    const DatasetReader reader(path);
    attempt([&] { (void)reader.env_args_json(); });
    for (const auto& key : reader.filter_keys()) attempt([&] { (void)reader.filter(key); });
  });
  return errors;
}

TEST(ChildRead, TheGlobalHeapReproducersAreErrors) {
  const std::string folder = std::string(QWM_SOURCE_DIR) + "/tests/fuzz/crashes/fuzz_robomimic/";
  // Its mask's strings crash libhdf5 already in the metadata walk, which reads small datasets.
  const std::string overflow = errors_of_reading(folder + "libhdf5_H5HG_read_heap_overflow.hdf5");
  EXPECT_NE(overflow.find("'" + folder + "libhdf5_H5HG_read_heap_overflow.hdf5': its metadata: libhdf5 crashed reading it"),
            std::string::npos) << overflow;
  EXPECT_NE(errors_of_reading(folder + "libhdf5_H5HG_read_hang.hdf5")
                .find("attribute 'env_args': libhdf5 did not finish reading it in 10000 ms"),
            std::string::npos);
  EXPECT_NE(errors_of_reading(folder + "libhdf5_H5HG_read_heap_overflow_attr.hdf5")
                .find("libhdf5_H5HG_read_heap_overflow_attr.hdf5"),
            std::string::npos);  // its demo group is damaged too: refused at open, before env_args
}

// fuzz_libero's finding: a damaged object header on which libhdf5's H5Aexists reads freed memory
// (ASan's report; without a sanitizer it goes unnoticed or crashes). Every file's metadata is
// walked in a child first (walk_metadata_in_child), so the sanitizer build ends in one line too.
TEST(ChildRead, TheObjectHeaderReproducerIsAnError) {
  const std::string path =
      std::string(QWM_SOURCE_DIR) + "/tests/fuzz/corpus/fuzz_libero/crash_libhdf5_H5O_msg_iterate_use_after_free.hdf5";
  try {
    const LiberoReader reader(path);
    ADD_FAILURE() << "the reproducer opened";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    EXPECT_NE(message.find(path), std::string::npos) << message;
  }
  EXPECT_NO_THROW(detail::walk_metadata_in_child(std::string(QWM_SOURCE_DIR) + "/tests/fuzz/corpus/fuzz_libero/two_demos_8px.hdf5"));
}

}  // namespace
}  // namespace qwm::envs::dataset
