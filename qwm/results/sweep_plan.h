#pragma once
// A sweep plan (plans/<name>.yaml; docs/results.md, "Sweeps"): tasks x systems x seeds, each
// task's budget, the evaluation schedule and the final evaluation. `qwm sweep` runs its cells into
// the results store, `qwm report` turns the store back into the plan's tables and figures.
//
// A system is one string: a config name (configs/<name>/<task>.yaml) or a config path in which
// {task} is replaced, then key=value overrides, then optionally as=<label> (required when there
// are overrides): "qwm-expo search.depth=4 as=qwm-expo-d4".
#include <cstdint>
#include <string>
#include <vector>

namespace qwm::config {
class FieldVisitor;
}

namespace qwm::results {

struct SweepPlan {
  std::string study;                   // results/<study>/ and runs/<study>/
  std::vector<std::string> tasks;
  std::vector<int64_t> env_steps;      // per task (in tasks order), or one for every task
  std::vector<int64_t> minutes;        // per task or one: a run's expected wall time until the store has measured ones
  std::vector<std::string> systems;
  std::vector<int64_t> seeds{0, 1, 2};
  std::vector<std::string> configs;    // layered after every system's config (e.g. configs/profiles/cpu.yaml)
  std::vector<std::string> overrides;  // key=value on every cell, before the system's own
  int64_t eval_points = 6;             // evaluations during training, every env_steps / eval_points
  int64_t eval_episodes = 20;
  int64_t final_episodes = 100;
  int64_t final_seed = 2'000'000'000;  // the final evaluation's first episode seed (not the training evaluations')
  int64_t checkpoint_every = 2000;
  int64_t demo_episodes = 200;         // qwm collect for a missing data/<task>_<quality>.hdf5
  int64_t world_model_steps = 5000;    // qwm train-wm for the systems that search
  std::vector<std::string> pairs;      // "A B": the report's paired differences A - B on every task
  void describe(config::FieldVisitor& v);
};

// Reads and checks a plan (config::ConfigError naming the file and the key).
SweepPlan load_plan(const std::string& path);

struct SystemSpec {
  std::string label, config;  // config: a path with {task}, or a name under configs/
  std::vector<std::string> overrides;
  std::string config_file(const std::string& task) const;
};
SystemSpec parse_system(const std::string& text);  // throws std::invalid_argument

// One run of the plan.
struct SweepCell {
  std::string task, system;
  int64_t seed = 0, env_steps = 0;
  double minutes = 0;                  // the plan's estimate
  std::string run_dir;                 // <runs_root>/<study>/<system>-<task>-s<seed>
  std::vector<std::string> config_files, overrides;  // what `qwm train` is given
};
// Seed-major order (every system of seed 0 first), so that a sweep cut short leaves whole seeds.
std::vector<SweepCell> expand_plan(const SweepPlan& plan, const std::string& runs_root);

// The plan's value for task i (a per-task list, or one value for all).
template <class T>
T per_task(const std::vector<T>& values, size_t task_index) {
  return values.size() == 1 ? values.front() : values.at(task_index);
}

}  // namespace qwm::results
