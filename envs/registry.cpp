#include "envs/env.h"

#include "envs/mujoco_util.h"
#include "envs/pixel_tasks.h"
#include "envs/tasks/tasks.h"

#include <fmt/format.h>

#include <functional>
#include <stdexcept>

namespace qwm::envs {
namespace {

using Factory = std::function<std::unique_ptr<Env>(const EnvOptions&)>;

const std::vector<std::pair<std::string, Factory>>& factories() {
  static const std::vector<std::pair<std::string, Factory>> table = {
      {"lift", tasks::make_lift},
      {"can", tasks::make_can},
      {"square", tasks::make_square},
      {"tool_hang", tasks::make_tool_hang},
      {"libero_2", tasks::make_libero_2},
      {"libero_28", tasks::make_libero_28},
      {"libero_29", tasks::make_libero_29},
      {"libero_60", tasks::make_libero_60},
      {"libero_79", tasks::make_libero_79},
      {"reach1d", tasks::make_reach1d},
  };
  return table;
}

using DenseReward = std::function<double(const mjModel*, const mjData*)>;

const std::vector<std::pair<std::string, DenseReward>>& dense_rewards() {
  static const std::vector<std::pair<std::string, DenseReward>> table = {{"lift", tasks::lift_dense_reward}};
  return table;
}

const DenseReward& dense_reward_of(const std::string& task) {
  for (const auto& [key, reward] : dense_rewards())
    if (key == task) return reward;
  throw std::invalid_argument(fmt::format("{}: no dense reward is defined for this task (tasks with one: {})", task,
                                          fmt::join(dense_reward_tasks(), ", ")));
}

const std::vector<std::pair<std::string, std::string>>& robosuite_names() {
  static const std::vector<std::pair<std::string, std::string>> table = {
      {"lift", "Lift"}, {"can", "PickPlaceCan"}, {"square", "NutAssemblySquare"}, {"tool_hang", "ToolHang"}};
  return table;
}

}  // namespace

std::string robosuite_name(const std::string& task) {
  for (const auto& [ours, theirs] : robosuite_names())
    if (ours == task) return theirs;
  return is_pixel_task(task) ? pixel_task_info(task).env_name() : task;
}

std::string task_of_env_name(const std::string& env_name) {
  for (const auto& task : env_names())
    if (robosuite_name(task) == env_name) return task;
  return "";
}

std::vector<std::string> env_names() {
  std::vector<std::string> names;
  for (const auto& entry : factories()) names.push_back(entry.first);
  return names;
}

std::vector<std::string> dense_reward_tasks() {
  std::vector<std::string> names;
  for (const auto& entry : dense_rewards()) names.push_back(entry.first);
  return names;
}

std::vector<double> dense_rewards_of_states(const std::string& task, const std::string& model_xml,
                                            const double* states, std::size_t count, std::size_t width) {
  const auto& reward = dense_reward_of(task);
  install_mujoco_handlers();
  const auto model = compile_model(model_xml);
  const mjModel* m = model.get();
  const std::size_t expected = 1 + static_cast<std::size_t>(m->nq + m->nv);
  if (width != expected)
    throw std::invalid_argument(
        fmt::format("{}: states rows have {} values, its scene needs {} (time, {} qpos, {} qvel)", task, width, expected, m->nq, m->nv));
  DataPtr data(mj_makeData(m));
  mjData* d = data.get();
  std::vector<double> rewards;
  for (std::size_t i = 0; i < count; ++i) {
    set_states_row(m, d, states + i * width);
    rewards.push_back(reward(m, d));
  }
  return rewards;
}

std::unique_ptr<Env> make_env(const std::string& name, const EnvOptions& options) {
  if (options.dense_reward) dense_reward_of(name);  // a task without one fails here, before building
  for (const auto& [key, factory] : factories()) {
    if (key == name) return factory(options);
  }
  throw std::invalid_argument(fmt::format("unknown env '{}'; valid envs: {}", name,
                                          fmt::join(env_names(), ", ")));
}

}  // namespace qwm::envs
