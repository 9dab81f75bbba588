#include "qwm/background_worker.h"

#include <torch/torch.h>

#include <utility>

namespace qwm {

BackgroundWorker::BackgroundWorker(int threads) : threads_(threads), thread_([this] { loop(); }) {}

BackgroundWorker::~BackgroundWorker() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  ready_.notify_one();
  thread_.join();
}

void BackgroundWorker::start(std::function<void()> job) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    job_ = std::move(job);
  }
  ready_.notify_one();
}

void BackgroundWorker::wait() {
  std::unique_lock<std::mutex> lock(mutex_);
  done_.wait(lock, [&] { return !job_; });
  if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
}

void BackgroundWorker::loop() {
  torch::set_num_threads(threads_);
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    ready_.wait(lock, [&] { return stopping_ || job_; });
    if (stopping_) return;
    lock.unlock();
    try {
      job_();
    } catch (...) {
      error_ = std::current_exception();
    }
    lock.lock();
    job_ = nullptr;
    done_.notify_one();
  }
}

}  // namespace qwm
