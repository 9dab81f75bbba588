#include "qwm/results/sweep_plan.h"

#include <fmt/format.h>

#include <algorithm>
#include <filesystem>
#include <sstream>
#include <stdexcept>

#include "qwm/config.h"

namespace fs = std::filesystem;

namespace qwm::results {

void SweepPlan::describe(config::FieldVisitor& v) {
  using config::at_least;
  v.field("study", study, "the study's name: results/<study>/ and runs/<study>/");
  v.field("tasks", tasks, "tasks to run (lift, can, square, tool_hang, reach1d, ...)");
  v.field("env_steps", env_steps, "env-step budget per task (in tasks order), or one for all", at_least(1));
  v.field("minutes", minutes, "expected minutes per run, per task or one for all (until the store has measured runs)", at_least(1));
  v.field("systems", systems, "\"<config> [key=value ...] [as=<label>]\"; config: configs/<config>/<task>.yaml or a path with {task}");
  v.field("seeds", seeds, "training seeds", at_least(0));
  v.field("configs", configs, "config files layered after every system's config");
  v.field("overrides", overrides, "key=value overrides of every cell (before the system's own)");
  v.field("eval_points", eval_points, "evaluations during training (every env_steps / eval_points)", at_least(1));
  v.field("eval_episodes", eval_episodes, "episodes per training evaluation", at_least(1));
  v.field("final_episodes", final_episodes, "episodes of the final evaluation", at_least(1));
  v.field("final_seed", final_seed, "first episode seed of the final evaluation", at_least(0));
  v.field("checkpoint_every", checkpoint_every, "env steps between checkpoints", at_least(1));
  v.field("demo_episodes", demo_episodes, "demos `qwm collect` writes for a missing data/<task>_<quality>.hdf5", at_least(1));
  v.field("world_model_steps", world_model_steps, "`qwm train-wm` steps for the systems that search", at_least(1));
  v.field("pairs", pairs, "\"A B\": paired differences A - B in the report");
}

namespace {

std::vector<std::string> words_of(const std::string& text) {
  std::istringstream in(text);
  std::vector<std::string> words;
  for (std::string word; in >> word;) words.push_back(word);
  return words;
}

void check_per_task(const std::string& key, size_t size, size_t tasks) {
  if (size != 1 && size != tasks)
    throw config::ConfigError(fmt::format("{}: give one value, or one per task ({} tasks), not {}", key, tasks, size));
}

constexpr double kMaxCells = 100000;  // far beyond any sweep; bounds what a damaged plan expands to

// Two equal entries would share run folders and result records.
template <class T>
void check_distinct(const std::string& key, const std::vector<T>& values) {
  for (size_t i = 0; i < values.size(); ++i)
    if (std::find(values.begin() + static_cast<std::ptrdiff_t>(i) + 1, values.end(), values[i]) != values.end())
      throw config::ConfigError(fmt::format("{}: '{}' is listed twice", key, values[i]));
}

void check_plan(const SweepPlan& plan) {
  if (plan.study.empty() || plan.study.find('/') != std::string::npos)
    throw config::ConfigError("study: give a name without '/' (it names results/<study>/)");
  if (plan.tasks.empty()) throw config::ConfigError("tasks: list at least one task");
  if (plan.systems.empty()) throw config::ConfigError("systems: list at least one system");
  if (plan.seeds.empty()) throw config::ConfigError("seeds: list at least one seed");
  check_per_task("env_steps", plan.env_steps.size(), plan.tasks.size());
  check_per_task("minutes", plan.minutes.size(), plan.tasks.size());
  for (size_t t = 0; t < plan.tasks.size(); ++t)
    if (per_task(plan.env_steps, t) % plan.eval_points != 0)
      throw config::ConfigError(fmt::format("env_steps {} of task {} is not a multiple of eval_points {}",
                                            per_task(plan.env_steps, t), plan.tasks[t], plan.eval_points));
  std::vector<std::string> labels;
  for (const auto& system : plan.systems) labels.push_back(parse_system(system).label);
  check_distinct("tasks", plan.tasks);
  check_distinct("systems' labels", labels);
  check_distinct("seeds", plan.seeds);
  const double cells = static_cast<double>(plan.tasks.size()) * static_cast<double>(labels.size()) *
                       static_cast<double>(plan.seeds.size());
  if (cells > kMaxCells)
    throw config::ConfigError(fmt::format("the plan has {:.0f} cells (tasks x systems x seeds), more than {:.0f}: "
                                          "split it into several plans", cells, kMaxCells));
  for (const auto& pair : plan.pairs) {
    const auto two = words_of(pair);
    if (two.size() != 2) throw config::ConfigError(fmt::format("pairs: '{}' must be two system labels, \"A B\"", pair));
    for (const auto& label : two)
      if (std::find(labels.begin(), labels.end(), label) == labels.end())
        throw config::ConfigError(fmt::format("pairs: '{}' is not a system of this plan ({})", label, fmt::join(labels, ", ")));
  }
}

}  // namespace

SweepPlan load_plan(const std::string& path) {
  if (!fs::is_regular_file(path)) throw config::ConfigError(fmt::format("plan '{}' does not exist", path));
  SweepPlan plan;
  try {
    config::load(config::describer(plan), {{path}, {}});
    check_plan(plan);
  } catch (const std::exception& e) {
    throw config::ConfigError(fmt::format("plan '{}': {}", path, e.what()));
  }
  return plan;
}

std::string SystemSpec::config_file(const std::string& task) const {
  if (config.find(".yaml") == std::string::npos) return fmt::format("configs/{}/{}.yaml", config, task);
  std::string path = config;
  for (size_t at = 0; (at = path.find("{task}", at)) != std::string::npos; at += task.size()) path.replace(at, 6, task);
  return path;
}

SystemSpec parse_system(const std::string& text) {
  const auto words = words_of(text);
  if (words.empty()) throw std::invalid_argument("systems: an entry is empty");
  SystemSpec spec;
  spec.config = words.front();
  for (size_t i = 1; i < words.size(); ++i) {
    if (words[i].rfind("as=", 0) == 0) spec.label = words[i].substr(3);
    else if (words[i].find('=') == std::string::npos)
      throw std::invalid_argument(fmt::format("systems: '{}' in \"{}\" is not key=value or as=<label>", words[i], text));
    else spec.overrides.push_back(words[i]);
  }
  if (spec.label.empty() && !spec.overrides.empty())
    throw std::invalid_argument(fmt::format("systems: \"{}\" has overrides: name it with as=<label>", text));
  if (spec.label.empty()) spec.label = fs::path(spec.config).stem().string();
  if (spec.label.find('/') != std::string::npos)
    throw std::invalid_argument(fmt::format("systems: label '{}' cannot hold '/'", spec.label));
  return spec;
}

std::vector<SweepCell> expand_plan(const SweepPlan& plan, const std::string& runs_root) {
  std::vector<SweepCell> cells;
  for (const auto seed : plan.seeds)
    for (size_t t = 0; t < plan.tasks.size(); ++t)
      for (const auto& text : plan.systems) {
        const auto system = parse_system(text);
        SweepCell cell;
        cell.task = plan.tasks[t];
        cell.system = system.label;
        cell.seed = seed;
        cell.env_steps = per_task(plan.env_steps, t);
        cell.minutes = static_cast<double>(per_task(plan.minutes, t));
        const std::string name = fmt::format("{}-{}-s{}", cell.system, cell.task, seed);
        cell.run_dir = (fs::path(runs_root) / plan.study / name).string();
        cell.config_files.push_back(system.config_file(cell.task));
        cell.config_files.insert(cell.config_files.end(), plan.configs.begin(), plan.configs.end());
        cell.overrides = {"name=" + name,
                          "runs_dir=" + (fs::path(runs_root) / plan.study).string(),
                          fmt::format("seed={}", seed),
                          fmt::format("train.env_steps={}", cell.env_steps),
                          fmt::format("train.eval_every={}", cell.env_steps / plan.eval_points),
                          fmt::format("train.eval_episodes={}", plan.eval_episodes),
                          fmt::format("train.checkpoint_every={}", plan.checkpoint_every),
                          "train.progress=false"};
        cell.overrides.insert(cell.overrides.end(), plan.overrides.begin(), plan.overrides.end());
        cell.overrides.insert(cell.overrides.end(), system.overrides.begin(), system.overrides.end());
        cells.push_back(std::move(cell));
      }
  return cells;
}

}  // namespace qwm::results
