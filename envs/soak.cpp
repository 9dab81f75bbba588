#include "envs/soak.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <random>
#include <thread>
#include <vector>

#include "envs/mujoco_util.h"

namespace qwm::envs {
namespace {

bool finite(const StepResult& step) {
  if (!std::isfinite(step.reward)) return false;
  for (const auto& [key, values] : step.obs.low_dim)
    for (double v : values)
      if (!std::isfinite(v)) return false;
  return true;
}

// One episode of random actions; adds its counts to `report`.
void soak_episode(Env& env, uint64_t episode_seed, int64_t episode, SoakReport& report) {
  env.reset(episode_seed);
  std::mt19937_64 rng(episode_seed);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  std::vector<double> action(env.action_dim());
  for (;;) {
    for (double& a : action) a = uniform(rng);
    const StepResult step = env.step(action);
    ++report.steps;
    if (!finite(step)) ++report.nonfinite_observations;
    if (step.unstable) {
      ++report.instabilities;
      if (report.first_unstable_episode < 0 || episode < report.first_unstable_episode)
        report.first_unstable_episode = episode;
    }
    if (step.terminated || step.truncated || step.unstable) {
      report.successes += step.success ? 1 : 0;
      report.truncations += step.truncated && !step.unstable ? 1 : 0;
      ++report.episodes;
      return;
    }
  }
}

}  // namespace

SoakReport soak(const std::function<std::unique_ptr<Env>()>& make, const SoakOptions& options) {
  install_mujoco_handlers();
  const auto started = std::chrono::steady_clock::now();
  const uint64_t warnings_before = mujoco_warning_count();
  const int workers = static_cast<int>(std::clamp<int64_t>(options.workers, 1, std::max<int64_t>(1, options.episodes)));
  std::vector<SoakReport> parts(workers);
  std::atomic<int64_t> next{0};
  std::exception_ptr failure;
  std::mutex failure_mutex;
  auto work = [&](SoakReport& part) {
    try {
      auto env = make();
      part.task = env->name();
      for (int64_t e = next++; e < options.episodes; e = next++) soak_episode(*env, options.seed + e, e, part);
    } catch (...) {
      std::lock_guard<std::mutex> lock(failure_mutex);
      if (!failure) failure = std::current_exception();
      next = options.episodes;  // the others stop after their episode
    }
  };
  std::vector<std::thread> threads;
  for (int w = 1; w < workers; ++w) threads.emplace_back(work, std::ref(parts[w]));
  work(parts[0]);
  for (auto& t : threads) t.join();
  if (failure) std::rethrow_exception(failure);

  SoakReport report;
  report.task = parts[0].task;
  for (const auto& part : parts) {
    report.episodes += part.episodes;
    report.steps += part.steps;
    report.instabilities += part.instabilities;
    report.nonfinite_observations += part.nonfinite_observations;
    report.successes += part.successes;
    report.truncations += part.truncations;
    if (part.first_unstable_episode >= 0 &&
        (report.first_unstable_episode < 0 || part.first_unstable_episode < report.first_unstable_episode))
      report.first_unstable_episode = part.first_unstable_episode;
  }
  report.mujoco_warnings = static_cast<int64_t>(mujoco_warning_count() - warnings_before);
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  return report;
}

}  // namespace qwm::envs
