#include "envs/experts/expert.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <tuple>

#include "envs/experts/skill.h"
#include "envs/task_registry.h"

namespace qwm::envs {
namespace {

std::string joined(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& name : names) out += (out.empty() ? "" : ", ") + name;
  return out;
}

// The expert's random stream is decorrelated from the env's, which uses the same integer seed.
std::mt19937_64 expert_rng(uint64_t seed) {
  std::seed_seq sequence{static_cast<uint32_t>(seed), static_cast<uint32_t>(seed >> 32), 0x5eedu, 0xe4f7u};
  return std::mt19937_64(sequence);
}

}  // namespace

std::vector<std::string> expert_qualities() { return {"ph", "mh"}; }

std::string mh_skill_tag(uint64_t seed) {
  auto rng = expert_rng(seed);
  return experts::sample_mixed_skill(rng).tag;
}

std::unique_ptr<Expert> make_expert(const std::string& task, const std::string& quality, uint64_t seed) {
  const auto tasks = expert_tasks();
  if (std::find(tasks.begin(), tasks.end(), task) == tasks.end()) {
    const auto known = env_names();
    const bool registered = std::find(known.begin(), known.end(), task) != known.end();
    throw std::invalid_argument((registered ? "task '" + task + "' has no scripted expert" : "unknown expert task '" + task + "'") +
                                " (valid: " + joined(tasks) + ")");
  }
  const auto make = task_entry(task).make_expert;
  if (quality != "ph" && quality != "mh")
    throw std::invalid_argument("unknown expert quality '" + quality + "' (valid: " +
                                joined(expert_qualities()) + ")");
  auto rng = expert_rng(seed);
  const experts::Skill skill = quality == "ph" ? experts::proficient_skill() : experts::sample_mixed_skill(rng);
  const uint64_t stream = rng();  // the expert's own noise stream, after the skill draw
  return make(skill, stream);
}

ExpertEpisode run_expert_episode(Env& env, Expert& expert, uint64_t env_seed, const ExpertStepCallback& on_step) {
  Observation obs = env.reset(env_seed);
  ExpertEpisode episode;
  for (;;) {
    std::vector<double> action = expert.act(obs, env);
    StepResult result = env.step(action);
    ++episode.length;
    if (on_step) on_step(obs, action, result);
    episode.success = episode.success || result.success;
    episode.unstable = episode.unstable || result.unstable;
    if (result.terminated || result.truncated || result.unstable) break;
    obs = std::move(result.obs);
  }
  episode.retries = expert.retries();
  episode.tag = expert.tag();
  episode.final_phase = expert.phase();
  return episode;
}

std::pair<double, double> wilson_interval(int successes, int trials, double z) {
  if (trials <= 0 || successes < 0 || successes > trials)
    throw std::invalid_argument("wilson_interval needs trials > 0 and 0 <= successes <= trials (got " +
                                std::to_string(successes) + " of " + std::to_string(trials) + ")");
  const double n = trials, p = successes / n, z2 = z * z;
  const double centre = (p + z2 / (2 * n)) / (1 + z2 / n);
  const double half = z * std::sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n);
  return {std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

ExpertEvaluation evaluate_expert(const std::string& task, const std::string& quality, int episodes,
                                 uint64_t seed, const EnvOptions& options) {
  if (episodes <= 0) throw std::invalid_argument("expert evaluation needs at least one episode");
  make_expert(task, quality, seed);  // validates task and quality before building the env
  auto env = make_env(task, options);
  ExpertEvaluation eval;
  eval.task = task;
  eval.quality = quality;
  eval.episodes = episodes;
  double total_length = 0, success_length = 0, total_retries = 0;
  for (int i = 0; i < episodes; ++i) {
    const uint64_t episode_seed = seed + static_cast<uint64_t>(i);
    auto expert = make_expert(task, quality, episode_seed);
    ExpertEpisode episode = run_expert_episode(*env, *expert, episode_seed);
    eval.successes += episode.success ? 1 : 0;
    eval.unstable += episode.unstable ? 1 : 0;
    total_length += episode.length;
    total_retries += episode.retries;
    if (episode.success) success_length += episode.length;
    eval.per_episode.push_back(std::move(episode));
  }
  eval.success_rate = static_cast<double>(eval.successes) / episodes;
  std::tie(eval.wilson_low, eval.wilson_high) = wilson_interval(eval.successes, episodes);
  eval.mean_length = total_length / episodes;
  eval.mean_success_length = eval.successes > 0 ? success_length / eval.successes : 0.0;
  eval.mean_retries = total_retries / episodes;
  return eval;
}

}  // namespace qwm::envs
