// The task registry (envs/task_registry.h) as its spec reads: every registered task makes its env
// and, where it has one, its expert, which acts on that env; a Robomimic task has a robosuite
// name, a LIBERO task its pixel facts; every list of tasks is the registry's; an unknown task or
// expert name is a one-line error listing the known ones.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "envs/experts/expert.h"
#include "envs/task_registry.h"
#include "error_of.h"
#include "test_env_strict.h"

namespace qwm::envs {
namespace {

using testing::MujocoStrictTest;

std::vector<std::string> names_where(bool (*keep)(const TaskEntry&)) {
  std::vector<std::string> names;
  for (const auto& entry : task_registry())
    if (keep(entry)) names.push_back(entry.name);
  return names;
}

class TaskRows : public MujocoStrictTest {};

TEST_F(TaskRows, EveryTaskMakesItsEnv) {
  for (const auto& entry : task_registry()) {
    auto env = make_env(entry.name);
    ASSERT_NE(env, nullptr) << entry.name;
    EXPECT_EQ(env->name(), entry.name);
    const auto obs = env->reset(3);
    EXPECT_FALSE(obs.flat().empty()) << entry.name;
  }
}

TEST_F(TaskRows, EveryExpertActsOnItsOwnTask) {
  for (const auto& entry : task_registry()) {
    if (entry.suite == TaskSuite::toy) {
      EXPECT_EQ(entry.make_expert, nullptr) << entry.name;  // reach1d's demos: qwm/reach_demos.h
      continue;
    }
    ASSERT_NE(entry.make_expert, nullptr) << entry.name << ": a Robomimic or LIBERO task needs its scripted expert";
    auto env = make_env(entry.name);
    auto expert = make_expert(entry.name, "ph", 4);
    const auto action = expert->act(env->reset(4), *env);  // another task's expert finds none of its bodies
    ASSERT_EQ(action.size(), static_cast<size_t>(env->action_dim())) << entry.name;
    for (double a : action) EXPECT_TRUE(std::isfinite(a) && std::abs(a) <= 1.0) << entry.name;
  }
}

TEST(TaskRegistry, EachSuiteHasItsFacts) {
  for (const auto& entry : task_registry()) {
    const bool robomimic = entry.suite == TaskSuite::robomimic, libero = entry.suite == TaskSuite::libero;
    EXPECT_EQ(!entry.robosuite_name.empty(), robomimic) << entry.name;
    EXPECT_EQ(entry.pixel.has_value(), libero) << entry.name;
    EXPECT_EQ(is_pixel_task(entry.name), libero) << entry.name;
    if (robomimic) EXPECT_EQ(robosuite_name(entry.name), entry.robosuite_name);
    if (libero) {
      EXPECT_EQ(entry.pixel->task, entry.name);
      EXPECT_EQ(pixel_task_info(entry.name).libero_index, entry.pixel->libero_index);
      EXPECT_EQ(robosuite_name(entry.name), entry.pixel->env_name());
    }
    if (robomimic || libero) EXPECT_EQ(task_of_env_name(robosuite_name(entry.name)), entry.name);
  }
  EXPECT_EQ(robosuite_name("can"), "PickPlaceCan");
  EXPECT_EQ(task_of_env_name("NoSuchEnv"), "");
}

TEST(TaskRegistry, EveryListIsTheRegistrys) {
  EXPECT_EQ(env_names(), names_where([](const TaskEntry&) { return true; }));
  EXPECT_EQ(expert_tasks(), names_where([](const TaskEntry& t) { return t.make_expert != nullptr; }));
  EXPECT_EQ(dense_reward_tasks(), names_where([](const TaskEntry& t) { return t.dense_reward != nullptr; }));
  std::vector<std::string> pixel_names;
  for (const auto& info : pixel_tasks()) pixel_names.push_back(info.task);
  EXPECT_EQ(pixel_names, names_where([](const TaskEntry& t) { return t.pixel.has_value(); }));
  const auto help = task_names_text();
  for (const auto& name : env_names()) {
    EXPECT_NE(help.find(name), std::string::npos) << name;
    EXPECT_NE(task_choices_text().find(name), std::string::npos) << name;
  }
  EXPECT_EQ(task_names_text([](const TaskEntry& t) { return t.suite == TaskSuite::toy; }), "reach1d");
}

TEST(TaskRegistry, NamesAreUniqueAndEveryRowIsComplete) {
  auto names = env_names();
  std::sort(names.begin(), names.end());
  EXPECT_EQ(std::adjacent_find(names.begin(), names.end()), names.end());
  for (const auto& entry : task_registry()) {
    EXPECT_FALSE(entry.name.empty());
    EXPECT_NE(entry.make_env, nullptr) << entry.name;
  }
}

TEST(TaskRegistry, ADenseRewardIsOnlyWhereARowHasOne) {
  for (const auto& entry : task_registry()) {
    EnvOptions dense;
    dense.dense_reward = true;
    if (entry.dense_reward) EXPECT_NE(make_env(entry.name, dense), nullptr) << entry.name;
    else EXPECT_THROW(make_env(entry.name, dense), std::invalid_argument) << entry.name;
  }
}

// An unknown name, or a task without an expert, is one line that names it and the known ones.
TEST(TaskRegistry, UnknownTaskOrExpertIsAOneLineErrorListingTheKnownOnes) {
  const auto env_error = test_util::error_of<std::invalid_argument>([] { make_env("lfit"); });
  const auto entry_error = test_util::error_of<std::invalid_argument>([] { task_entry("lfit"); });
  const auto expert_error = test_util::error_of<std::invalid_argument>([] { make_expert("lfit", "ph", 0); });
  const auto toy_error = test_util::error_of<std::invalid_argument>([] { make_expert("reach1d", "ph", 0); });
  for (const auto& message : {env_error, entry_error, expert_error, toy_error}) {
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    EXPECT_NE(message.find("tool_hang"), std::string::npos) << message;
    EXPECT_NE(message.find("libero_79"), std::string::npos) << message;
  }
  EXPECT_NE(env_error.find("'lfit'"), std::string::npos) << env_error;
  EXPECT_NE(expert_error.find("'lfit'"), std::string::npos) << expert_error;
  EXPECT_NE(toy_error.find("'reach1d'"), std::string::npos) << toy_error;
  EXPECT_NE(env_error.find("reach1d"), std::string::npos) << env_error;
}

}  // namespace
}  // namespace qwm::envs
