// train.overlap's learner thread: a job runs beside the caller, and what it throws reaches wait().
#include <gtest/gtest.h>

#include <atomic>
#include <stdexcept>
#include <thread>

#include "qwm/background_worker.h"

namespace qwm {
namespace {

TEST(BackgroundWorker, RunsEachJobOnItsOwnThreadAndRethrows) {
  BackgroundWorker worker(1);
  std::thread::id ran_on;
  int runs = 0;
  for (int i = 0; i < 3; ++i) {
    worker.start([&] {
      ran_on = std::this_thread::get_id();
      ++runs;
    });
    worker.wait();
  }
  EXPECT_EQ(runs, 3);
  EXPECT_NE(ran_on, std::this_thread::get_id());
  worker.start([] { throw std::runtime_error("the learner failed"); });
  EXPECT_THROW(worker.wait(), std::runtime_error);
  worker.start([&] { ++runs; });  // still usable after an error
  worker.wait();
  EXPECT_EQ(runs, 4);
}

}  // namespace
}  // namespace qwm
