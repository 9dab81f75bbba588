#pragma once
// Scripted expert demonstrators (docs/envs.md): waypoint controllers over the
// same 7-D OSC action interface a policy uses, one phase state machine per task.
//
//   auto env = qwm::envs::make_env("lift");
//   auto expert = qwm::envs::make_expert("lift", "ph", /*seed=*/7);
//   auto obs = env->reset(7);
//   for (;;) { auto step = env->step(expert->act(obs, *env)); obs = step.obs;
//              if (step.terminated || step.truncated) break; }
//
// Qualities: "ph" (proficient human: clean, near-optimal) and "mh" (multi-human: a skill level
// sampled from the seed, tagged "worse" / "okay" / "better"; slower, noisier, hesitations, retries).
// One Expert drives one episode; make a new one (with a new seed) for the next.
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "envs/env.h"

namespace qwm::envs {

class Expert {
 public:
  virtual ~Expert() = default;
  // The next action (7-D, in [-1, 1]) for the current observation. Reads object poses from the
  // env's MuJoCo model/data; never steps or modifies the env.
  virtual std::vector<double> act(const Observation& obs, Env& env) = 0;
  // "ph" for proficient demos; for mh the sampled skill level: "worse", "okay" or "better".
  virtual std::string tag() const = 0;
  // The current phase of the state machine ("approach", "descend", "grasp", ...).
  virtual std::string phase() const = 0;
  // Grasps that failed (deliberately or not) and were retried so far.
  virtual int retries() const = 0;
};

// The expert the task registry names for `task`. Unknown task or quality -> std::invalid_argument
// listing the valid ones.
std::unique_ptr<Expert> make_expert(const std::string& task, const std::string& quality, uint64_t seed);
std::vector<std::string> expert_tasks();      // the registry's tasks with a scripted expert (envs/task_registry.h)
std::vector<std::string> expert_qualities();  // {"ph", "mh"}
// The mh skill level a seed draws, without building an expert ("worse" | "okay" | "better").
std::string mh_skill_tag(uint64_t seed);

// One expert episode. `on_step(obs_before, action, result)` sees every transition (for recording
// demonstrations); it may be empty.
using ExpertStepCallback =
    std::function<void(const Observation& obs, const std::vector<double>& action, const StepResult& result)>;

struct ExpertEpisode {
  bool success = false;
  bool unstable = false;
  int length = 0;  // env steps taken
  int retries = 0;
  std::string tag;
  std::string final_phase;
};

ExpertEpisode run_expert_episode(Env& env, Expert& expert, uint64_t env_seed,
                                 const ExpertStepCallback& on_step = {});

// Episode i uses env seed `seed + i` and expert seed `seed + i` (the skill level of an mh expert
// therefore follows the episode seed).
struct ExpertEvaluation {
  std::string task, quality;
  int episodes = 0, successes = 0, unstable = 0;
  double success_rate = 0, wilson_low = 0, wilson_high = 0;  // 95 % Wilson score interval
  double mean_length = 0;             // over all episodes
  double mean_success_length = 0;     // over successful episodes (0 if none)
  double mean_retries = 0;
  std::vector<ExpertEpisode> per_episode;
};

ExpertEvaluation evaluate_expert(const std::string& task, const std::string& quality, int episodes,
                                 uint64_t seed, const EnvOptions& options = {});

// Wilson score interval for `successes` out of `trials` at normal quantile z (1.96 = 95 %).
// trials must be > 0 and 0 <= successes <= trials (std::invalid_argument otherwise).
std::pair<double, double> wilson_interval(int successes, int trials, double z = 1.96);

}  // namespace qwm::envs
