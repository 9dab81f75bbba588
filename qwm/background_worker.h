#pragma once
// One thread that runs a job while its owner goes on: train.overlap's learner (qwm/trainer.cpp).
#include <condition_variable>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>

namespace qwm {

class BackgroundWorker {
 public:
  // The thread runs LibTorch with `threads` intra-op threads (OpenMP's count is per calling thread).
  explicit BackgroundWorker(int threads);
  ~BackgroundWorker();
  BackgroundWorker(const BackgroundWorker&) = delete;
  BackgroundWorker& operator=(const BackgroundWorker&) = delete;

  // Starts `job` on the thread; one job at a time (wait() before the next).
  void start(std::function<void()> job);
  // Waits for the job to end; rethrows what it threw.
  void wait();

 private:
  void loop();

  std::mutex mutex_;
  std::condition_variable ready_, done_;
  std::function<void()> job_;
  std::exception_ptr error_;
  bool stopping_ = false;
  int threads_;
  std::thread thread_;
};

}  // namespace qwm
