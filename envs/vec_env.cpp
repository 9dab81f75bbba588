#include "envs/vec_env.h"

#include "envs/task_env.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <stdexcept>

namespace qwm::envs {

VecEnv::VecEnv(const std::string& task, int num_envs, const VecEnvOptions& options) : options_(options) {
  if (num_envs <= 0) throw std::invalid_argument(fmt::format("VecEnv needs num_envs >= 1, got {}", num_envs));
  if (options.num_threads < 0) {
    throw std::invalid_argument(fmt::format("VecEnv num_threads must be >= 0 (0 = auto), got {}", options.num_threads));
  }
  EnvOptions env_options = options.env;
  env_options.cameras.clear();
  for (int i = 0; i < num_envs; ++i) {
    envs_.push_back(make_env(task, env_options));
    auto* task_env = dynamic_cast<TaskEnv*>(envs_.back().get());
    if (!task_env) throw std::logic_error(fmt::format("VecEnv: env '{}' is not a TaskEnv", task));
    task_envs_.push_back(task_env);
  }
  obs_dim_ = task_envs_[0]->low_dim_size();
  next_seed_.assign(num_envs, 0);
  const int hardware = std::max(1u, std::thread::hardware_concurrency());
  num_threads_ = options.num_threads > 0 ? options.num_threads : std::min(num_envs, hardware);
  num_threads_ = std::min(num_threads_, num_envs);
  errors_.resize(num_threads_);
  for (int w = 1; w < num_threads_; ++w) workers_.emplace_back([this, w] { worker_loop(w); });
}

VecEnv::~VecEnv() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  work_ready_.notify_all();
  for (auto& worker : workers_) worker.join();
}

Env& VecEnv::env(int index) {
  if (index < 0 || index >= num_envs()) {
    throw std::out_of_range(fmt::format("VecEnv::env: index {} outside [0, {})", index, num_envs()));
  }
  return *envs_[index];
}

void VecEnv::worker_loop(int worker) {
  uint64_t seen = 0;
  while (true) {
    const std::function<void(int)>* work = nullptr;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      work_ready_.wait(lock, [&] { return stopping_ || generation_ != seen; });
      if (stopping_) return;
      seen = generation_;
      work = work_;
    }
    try {
      (*work)(worker);
    } catch (...) {
      errors_[worker] = std::current_exception();
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (--pending_ == 0) work_done_.notify_one();
    }
  }
}

// Runs work(share) for every share 0..num_threads-1; share s owns envs s, s + T, s + 2T, ...
void VecEnv::run_parallel(const std::function<void(int)>& work) {
  std::fill(errors_.begin(), errors_.end(), nullptr);
  if (num_threads_ > 1) {
    std::lock_guard<std::mutex> lock(mutex_);
    work_ = &work;
    pending_ = num_threads_ - 1;
    ++generation_;
  }
  work_ready_.notify_all();
  try {
    work(0);
  } catch (...) {
    errors_[0] = std::current_exception();
  }
  if (num_threads_ > 1) {
    std::unique_lock<std::mutex> lock(mutex_);
    work_done_.wait(lock, [&] { return pending_ == 0; });
  }
  for (auto& error : errors_) {
    if (error) std::rethrow_exception(error);
  }
}

at::Tensor VecEnv::reset(uint64_t seed) {
  const int n = num_envs();
  at::Tensor obs = torch::empty({n, obs_dim_}, torch::kFloat32);
  float* out = obs.data_ptr<float>();
  std::vector<double> row_buffer(static_cast<size_t>(num_threads_) * obs_dim_);
  run_parallel([&](int share) {
    double* row = row_buffer.data() + static_cast<size_t>(share) * obs_dim_;
    for (int i = share; i < n; i += num_threads_) {
      next_seed_[i] = seed + i;
      envs_[i]->reset(next_seed_[i]);
      next_seed_[i] += n;
      task_envs_[i]->flat_observation(row);
      std::copy(row, row + obs_dim_, out + static_cast<size_t>(i) * obs_dim_);
    }
  });
  return obs;
}

VecStep VecEnv::step(const at::Tensor& actions) {
  const int n = num_envs();
  if (actions.dim() != 2 || actions.size(0) != n || actions.size(1) != action_dim()) {
    throw std::invalid_argument(fmt::format("VecEnv::step needs actions of shape [{}, {}], got {}", n,
                                            action_dim(), fmt::join(actions.sizes(), " x ")));
  }
  at::Tensor actions_cpu = actions.to(torch::kCPU, torch::kFloat64).contiguous();
  const double* action_data = actions_cpu.data_ptr<double>();

  VecStep result;
  result.obs = torch::empty({n, obs_dim_}, torch::kFloat32);
  result.final_obs = torch::empty({n, obs_dim_}, torch::kFloat32);
  result.reward = torch::empty({n}, torch::kFloat32);
  for (at::Tensor* flag : {&result.terminated, &result.truncated, &result.success, &result.unstable}) {
    *flag = torch::empty({n}, torch::kBool);
  }
  float* obs = result.obs.data_ptr<float>();
  float* final_obs = result.final_obs.data_ptr<float>();
  float* reward = result.reward.data_ptr<float>();
  bool* terminated = result.terminated.data_ptr<bool>();
  bool* truncated = result.truncated.data_ptr<bool>();
  bool* success = result.success.data_ptr<bool>();
  bool* unstable = result.unstable.data_ptr<bool>();

  std::vector<double> row_buffer(static_cast<size_t>(num_threads_) * obs_dim_);
  run_parallel([&](int share) {
    double* row = row_buffer.data() + static_cast<size_t>(share) * obs_dim_;
    std::vector<double> action(7);
    for (int i = share; i < n; i += num_threads_) {
      std::copy(action_data + 7 * i, action_data + 7 * i + 7, action.begin());
      StepResult step = envs_[i]->step(action);
      reward[i] = static_cast<float>(step.reward);
      terminated[i] = step.terminated;
      truncated[i] = step.truncated;
      success[i] = step.success;
      unstable[i] = step.unstable;
      const size_t offset = static_cast<size_t>(i) * obs_dim_;
      task_envs_[i]->flat_observation(row);
      std::copy(row, row + obs_dim_, final_obs + offset);
      if (options_.auto_reset && task_envs_[i]->episode_over()) {
        envs_[i]->reset(next_seed_[i]);
        next_seed_[i] += n;
        task_envs_[i]->flat_observation(row);
      }
      std::copy(row, row + obs_dim_, obs + offset);
    }
  });
  return result;
}

}  // namespace qwm::envs
