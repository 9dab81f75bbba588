#pragma once
// The task registry: one row per task (envs/registry.cpp), from which make_env, make_expert,
// env_names, expert_tasks, dense_reward_tasks, robosuite_name, pixel_tasks and the task lists of
// the CLI's help and the config's reference are derived. Adding a task: docs/training.md
// "Adding an agent or a task".
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "envs/env.h"
#include "envs/pixel_tasks.h"

namespace qwm::envs {

class Expert;
namespace experts {
struct Skill;
}

// Where a task comes from: what its files look like and which facts it must have.
enum class TaskSuite {
  robomimic,  // a state task of Robomimic's: a robosuite name, a scripted expert
  libero,     // a LIBERO-90 pixel task: its PixelTaskInfo, a scripted expert
  toy,        // no MuJoCo, no files (reach1d)
};

using EnvFactory = std::unique_ptr<Env> (*)(const EnvOptions& options);
// The expert of one episode, driven by `skill` with its own noise stream `seed` (make_expert
// draws both from the episode's seed).
using ExpertFactory = std::unique_ptr<Expert> (*)(const experts::Skill& skill, uint64_t seed);
using DenseRewardFn = double (*)(const mjModel* model, const mjData* data);

struct TaskEntry {
  std::string name;  // make_env's name, the config's `task`, `qwm collect --task`
  TaskSuite suite;
  EnvFactory make_env;
  ExpertFactory make_expert = nullptr;  // nullptr: no scripted expert
  DenseRewardFn dense_reward = nullptr;  // nullptr: the sparse reward only (EnvOptions::dense_reward)
  std::string robosuite_name;            // Robomimic's env_args.env_name; "" off the robomimic suite
  std::optional<PixelTaskInfo> pixel;    // the libero suite's facts (its `task` is `name`)
};

// Every task, in the order the lists and help strings show them.
const std::vector<TaskEntry>& task_registry();
// The row of `name`; an unknown name throws std::invalid_argument listing the known ones.
const TaskEntry& task_entry(const std::string& name);
// "lift | can | ... | reach1d": the names of the tasks `keep` accepts (all by default), for help strings.
std::string task_names_text(bool (*keep)(const TaskEntry&) = nullptr);
// The config's `task` doc string: every task, grouped by suite ("... (Robomimic) | ... (LIBERO pixels) | ...").
std::string task_choices_text();

}  // namespace qwm::envs
