#include "envs/task_registry.h"

#include "envs/experts/task_experts.h"
#include "envs/mujoco_util.h"
#include "envs/tasks/tasks.h"

#include <fmt/format.h>

#include <algorithm>
#include <stdexcept>

namespace qwm::envs {
namespace {

// A LIBERO-90 task's facts (envs/pixel_tasks.h); its `task` is filled in from the row's name.
PixelTaskInfo libero(int index, std::string scene, std::string problem, std::string instruction, std::string goal) {
  return {"", index, std::move(scene), std::move(problem), std::move(instruction), std::move(goal)};
}

std::vector<TaskEntry> rows() {
  using S = TaskSuite;
  namespace t = tasks;
  namespace x = experts;
  const std::string kitchen = "libero_kitchen_tabletop_manipulation";
  // One row per task: name, suite, env, expert, dense reward, robosuite name, LIBERO facts.
  return {
      {"lift", S::robomimic, t::make_lift, x::make_lift_expert, t::lift_dense_reward, "Lift", {}},
      {"can", S::robomimic, t::make_can, x::make_can_expert, nullptr, "PickPlaceCan", {}},
      {"square", S::robomimic, t::make_square, x::make_square_expert, nullptr, "NutAssemblySquare", {}},
      {"tool_hang", S::robomimic, t::make_tool_hang, x::make_tool_hang_expert, nullptr, "ToolHang", {}},
      {"libero_2", S::libero, t::make_libero_2, x::make_bowl_in_drawer_expert, nullptr, "",
       libero(2, "KITCHEN_SCENE10", kitchen, "put the black bowl in the top drawer of the cabinet",
              "(In akita_black_bowl_1 wooden_cabinet_1_top_region)")},
      {"libero_28", S::libero, t::make_libero_28, x::make_close_drawer_expert, nullptr, "",
       libero(28, "KITCHEN_SCENE5", kitchen, "close the top drawer of the cabinet", "(Close white_cabinet_1_top_region)")},
      {"libero_29", S::libero, t::make_libero_29, x::make_bowl_in_drawer_expert, nullptr, "",
       libero(29, "KITCHEN_SCENE5", kitchen, "put the black bowl in the top drawer of the cabinet",
              "(In akita_black_bowl_1 white_cabinet_1_top_region)")},
      {"libero_60", S::libero, t::make_libero_60, x::make_bowl_in_tray_expert, nullptr, "",
       libero(60, "LIVING_ROOM_SCENE4", "libero_living_room_tabletop_manipulation",
              "pick up the black bowl on the left and put it in the tray", "(In akita_black_bowl_1 wooden_tray_1_contain_region)")},
      {"libero_79", S::libero, t::make_libero_79, x::make_book_in_caddy_expert, nullptr, "",
       libero(79, "STUDY_SCENE2", "libero_study_tabletop_manipulation",
              "pick up the book and place it in the left compartment of the caddy",
              "(In black_book_1 desk_caddy_1_left_contain_region)")},
      {"reach1d", S::toy, t::make_reach1d, nullptr, nullptr, "", {}},
  };
}

std::vector<std::string> names_where(bool (*keep)(const TaskEntry&)) {
  std::vector<std::string> names;
  for (const auto& entry : task_registry())
    if (!keep || keep(entry)) names.push_back(entry.name);
  return names;
}

bool has_dense_reward(const TaskEntry& entry) { return entry.dense_reward != nullptr; }
bool has_expert(const TaskEntry& entry) { return entry.make_expert != nullptr; }

DenseRewardFn dense_reward_of(const std::string& task) {
  const auto reward = task_entry(task).dense_reward;
  if (!reward)
    throw std::invalid_argument(fmt::format("{}: no dense reward is defined for this task (tasks with one: {})", task,
                                            fmt::join(dense_reward_tasks(), ", ")));
  return reward;
}

}  // namespace

const std::vector<TaskEntry>& task_registry() {
  static const std::vector<TaskEntry> table = [] {
    auto entries = rows();
    for (auto& entry : entries)
      if (entry.pixel) entry.pixel->task = entry.name;
    return entries;
  }();
  return table;
}

const TaskEntry& task_entry(const std::string& name) {
  for (const auto& entry : task_registry())
    if (entry.name == name) return entry;
  throw std::invalid_argument(fmt::format("unknown env '{}'; valid envs: {}", name, fmt::join(env_names(), ", ")));
}

std::string task_names_text(bool (*keep)(const TaskEntry&)) { return fmt::format("{}", fmt::join(names_where(keep), " | ")); }

std::string task_choices_text() {
  const auto of = [](TaskSuite suite) {
    std::vector<std::string> names;
    for (const auto& entry : task_registry())
      if (entry.suite == suite) names.push_back(entry.name);
    return fmt::format("{}", fmt::join(names, " | "));
  };
  return fmt::format("{} (Robomimic) | {} (LIBERO, pixels) | {} (toy)", of(TaskSuite::robomimic), of(TaskSuite::libero),
                     of(TaskSuite::toy));
}

std::unique_ptr<Env> make_env(const std::string& name, const EnvOptions& options) {
  const auto& entry = task_entry(name);
  if (options.dense_reward) dense_reward_of(name);  // a task without one fails here, before building
  return entry.make_env(options);
}

std::vector<std::string> env_names() { return names_where(nullptr); }

std::vector<std::string> dense_reward_tasks() { return names_where(has_dense_reward); }

std::vector<std::string> expert_tasks() { return names_where(has_expert); }

std::string robosuite_name(const std::string& task) {
  for (const auto& entry : task_registry()) {
    if (entry.name != task) continue;
    if (!entry.robosuite_name.empty()) return entry.robosuite_name;
    if (entry.pixel) return entry.pixel->env_name();
  }
  return task;
}

std::string task_of_env_name(const std::string& env_name) {
  for (const auto& task : env_names())
    if (robosuite_name(task) == env_name) return task;
  return "";
}

const std::vector<PixelTaskInfo>& pixel_tasks() {
  static const std::vector<PixelTaskInfo> infos = [] {
    std::vector<PixelTaskInfo> out;
    for (const auto& entry : task_registry())
      if (entry.pixel) out.push_back(*entry.pixel);
    return out;
  }();
  return infos;
}

const std::vector<std::string>& pixel_task_cameras() {
  static const std::vector<std::string> cameras = {"agentview", "robot0_eye_in_hand"};
  return cameras;
}

bool is_pixel_task(const std::string& task) {
  const auto& infos = pixel_tasks();
  return std::any_of(infos.begin(), infos.end(), [&](const PixelTaskInfo& info) { return info.task == task; });
}

const PixelTaskInfo& pixel_task_info(const std::string& task) {
  std::vector<std::string> names;
  for (const auto& info : pixel_tasks()) {
    if (info.task == task) return info;
    names.push_back(info.task);
  }
  throw std::invalid_argument(fmt::format("'{}' is not a pixel task; pixel tasks: {}", task, fmt::join(names, ", ")));
}

std::vector<double> dense_rewards_of_states(const std::string& task, const std::string& model_xml,
                                            const double* states, std::size_t count, std::size_t width) {
  const auto reward = dense_reward_of(task);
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

}  // namespace qwm::envs
