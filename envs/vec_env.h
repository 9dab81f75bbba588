#pragma once
// VecEnv: many envs of one task stepped in parallel on a small persistent thread pool, with
// batched low-dim observations as a float32 tensor [num_envs, obs_dim]. The only torch in envs.
// Each env has its own mjData; envs of a task share one immutable mjModel where the task allows
// (lift resizes its cube per episode and keeps a private model per env).
#include <ATen/core/Tensor.h>

#include "envs/env.h"

#include <condition_variable>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

namespace qwm::envs {

class TaskEnv;

struct VecEnvOptions {
  EnvOptions env;          // per-env options (cameras are ignored: low-dim only)
  int num_threads = 0;     // 0 = min(num_envs, hardware threads); 1 = step on the caller's thread
  bool auto_reset = true;  // reset finished envs inside step (final_obs keeps their last obs)
};

struct VecStep {
  at::Tensor obs;         // [B, obs_dim] float32: the next obs (after auto-reset: the new episode's)
  at::Tensor final_obs;   // [B, obs_dim] float32: the obs that ended the step (before any reset)
  at::Tensor reward;      // [B] float32
  at::Tensor terminated;  // [B] bool: success (TD terminal)
  at::Tensor truncated;   // [B] bool: horizon or instability (not a TD terminal)
  at::Tensor success;     // [B] bool
  at::Tensor unstable;    // [B] bool
};

class VecEnv {
 public:
  VecEnv(const std::string& task, int num_envs, const VecEnvOptions& options = {});
  ~VecEnv();
  VecEnv(const VecEnv&) = delete;
  VecEnv& operator=(const VecEnv&) = delete;

  int num_envs() const { return static_cast<int>(envs_.size()); }
  int obs_dim() const { return obs_dim_; }
  int action_dim() const { return 7; }
  int num_threads() const { return num_threads_; }

  // Resets every env; env i gets seed + i, and its later auto-resets continue that stream
  // (episode k of env i uses seed + i + k * num_envs).
  at::Tensor reset(uint64_t seed);
  // actions: [B, 7] (any floating dtype, CPU). Without auto_reset, stepping a finished env throws.
  VecStep step(const at::Tensor& actions);

  Env& env(int index);

 private:
  void run_parallel(const std::function<void(int)>& work);
  void worker_loop(int worker);

  std::vector<std::unique_ptr<Env>> envs_;
  std::vector<TaskEnv*> task_envs_;
  std::vector<uint64_t> next_seed_;
  VecEnvOptions options_;
  int obs_dim_ = 0;
  int num_threads_ = 1;

  // Persistent pool: the caller runs share 0, workers 1..num_threads-1.
  std::vector<std::thread> workers_;
  std::mutex mutex_;
  std::condition_variable work_ready_, work_done_;
  const std::function<void(int)>* work_ = nullptr;
  uint64_t generation_ = 0;
  int pending_ = 0;
  bool stopping_ = false;
  std::vector<std::exception_ptr> errors_;
};

}  // namespace qwm::envs
