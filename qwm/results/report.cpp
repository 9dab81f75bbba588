#include "qwm/results/report.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <numeric>
#include <set>
#include <sstream>

#include "qwm/evaluator.h"  // paired_difference
#include "qwm/learning_curves.h"

namespace fs = std::filesystem;

namespace qwm::results {

double t_quantile_975(int df) {
  static const double small[] = {12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228};
  if (df < 1) throw std::invalid_argument("t_quantile_975: df must be at least 1");
  if (df <= 10) return small[df - 1];
  const double z = 1.959964, d = df;  // Cornish-Fisher expansion: within 1e-3 from df 11 on
  return z + (z * z * z + z) / (4 * d) + (5 * std::pow(z, 5) + 16 * z * z * z + 3 * z) / (96 * d * d);
}

namespace {

struct Spread {
  double mean = 0, std = 0;
};
Spread spread_of(const std::vector<double>& values) {
  Spread s;
  if (values.empty()) return s;
  s.mean = std::accumulate(values.begin(), values.end(), 0.0) / static_cast<double>(values.size());
  double squares = 0;
  for (double v : values) squares += (v - s.mean) * (v - s.mean);
  s.std = values.size() > 1 ? std::sqrt(squares / static_cast<double>(values.size() - 1)) : 0;  // over seeds: n - 1
  return s;
}

double auc_of(const RunResult& r) {
  std::vector<double> steps, values;
  for (const auto& p : r.curve) {
    steps.push_back(static_cast<double>(p.env_steps));
    values.push_back(p.success);
  }
  return steps.empty() ? 0 : normalized_auc(steps, values);
}

std::string short_commit(const std::string& commit) {
  const bool dirty = commit.find("+dirty") != std::string::npos;
  return commit.substr(0, std::min<size_t>(commit.size(), 7)) + (dirty ? "+dirty" : "");
}

// The records of one task of the plan, by system label and seed; the rest are said and left out.
struct TaskResults {
  std::map<std::string, std::map<int64_t, const RunResult*>> by_system;
  std::vector<std::string> notes;
};

TaskResults select_task(const SweepPlan& plan, size_t t, const std::vector<RunResult>& results) {
  TaskResults out;
  const auto& task = plan.tasks[t];
  std::set<std::string> labels;
  for (const auto& s : plan.systems) labels.insert(parse_system(s).label);
  std::map<std::string, int> checksums;
  for (const auto& r : results) {
    if (r.study != plan.study || r.task != task || !labels.count(r.system)) continue;
    if (std::find(plan.seeds.begin(), plan.seeds.end(), r.seed) == plan.seeds.end()) continue;
    if (r.env_steps != per_task(plan.env_steps, t) || r.final_eval.result.episodes != plan.final_episodes) {
      out.notes.push_back(fmt::format("left out {} s{}: {} env steps and {} final episodes, the plan has {} and {}",
                                      r.system, r.seed, r.env_steps, r.final_eval.result.episodes,
                                      per_task(plan.env_steps, t), plan.final_episodes));
      continue;
    }
    out.by_system[r.system][r.seed] = &r;
    ++checksums[r.data.checksum];
  }
  if (checksums.size() > 1) {
    std::vector<std::string> parts;
    for (const auto& [sum, n] : checksums) parts.push_back(fmt::format("{} ({} runs)", sum.empty() ? "none" : sum, n));
    out.notes.push_back(fmt::format("**the runs read different demo files**: {}", fmt::join(parts, ", ")));
  }
  return out;
}

std::string system_row(const std::string& label, const std::map<int64_t, const RunResult*>& seeds, size_t planned) {
  std::vector<double> finals, aucs, minutes;
  std::vector<std::string> per_seed;
  std::set<std::string> commits;
  for (const auto& [seed, r] : seeds) {
    const auto& e = r->final_eval.result;
    finals.push_back(e.success_rate);
    aucs.push_back(auc_of(*r));
    minutes.push_back(r->wall_seconds / 60);
    commits.insert(short_commit(r->commit));
    per_seed.push_back(fmt::format("s{} {:.2f} [{:.2f}, {:.2f}]", seed, e.success_rate, e.wilson_low, e.wilson_high));
  }
  const auto f = spread_of(finals), a = spread_of(aucs), m = spread_of(minutes);
  const std::string commit_text = commits.size() > 1 ? fmt::format("**mixed**: {}", fmt::join(commits, ", "))
                                                     : fmt::format("{}", fmt::join(commits, ", "));
  return fmt::format("| {} | {}/{} | {:.3f} +- {:.3f} | {} | {:.3f} +- {:.3f} | {:.0f} | {} |\n", label, seeds.size(),
                     planned, f.mean, f.std, fmt::join(per_seed, "; "), a.mean, a.std, m.mean, commit_text);
}

std::string pair_line(const std::string& a, const std::string& b, const TaskResults& task) {
  const auto ia = task.by_system.find(a), ib = task.by_system.find(b);
  if (ia == task.by_system.end() || ib == task.by_system.end()) return fmt::format("- {} - {}: no seed has both\n", a, b);
  std::vector<double> finals, aucs;
  std::vector<std::string> per_seed;
  std::vector<int> episodes_a, episodes_b;
  for (const auto& [seed, ra] : ia->second) {
    const auto found = ib->second.find(seed);
    if (found == ib->second.end()) continue;
    const auto& ea = ra->final_eval.result;
    const auto& eb = found->second->final_eval.result;
    finals.push_back(ea.success_rate - eb.success_rate);
    aucs.push_back(auc_of(*ra) - auc_of(*found->second));
    per_seed.push_back(fmt::format("s{} {:+.2f}", seed, finals.back()));
    if (ra->final_eval.seed == found->second->final_eval.seed && ea.episodes == eb.episodes) {
      episodes_a.insert(episodes_a.end(), ea.episode_success.begin(), ea.episode_success.end());
      episodes_b.insert(episodes_b.end(), eb.episode_success.begin(), eb.episode_success.end());
    }
  }
  if (finals.empty()) return fmt::format("- {} - {}: no seed has both\n", a, b);
  const auto f = spread_of(finals), auc = spread_of(aucs);
  const auto n = finals.size();
  std::string seed_interval = "one seed: no interval over seeds";
  if (n > 1) {
    const double half = t_quantile_975(static_cast<int>(n) - 1) * f.std / std::sqrt(static_cast<double>(n));
    seed_interval = fmt::format("95% t interval over seeds [{:+.3f}, {:+.3f}]", f.mean - half, f.mean + half);
  }
  std::string episode_text;
  if (!episodes_a.empty()) {
    const auto d = paired_difference(episodes_a, episodes_b);
    episode_text = fmt::format("; episode-paired over {} episodes {:+.3f} [{:+.3f}, {:+.3f}] (only {} {}, only {} {})",
                               episodes_a.size(), d.difference, d.low, d.high, a, d.first_only, b, d.second_only);
  }
  return fmt::format("- **{} - {}** over {} seeds ({}): final {:+.3f}, {}{}; AUC {:+.3f} +- {:.3f}\n", a, b, n,
                     fmt::join(per_seed, ", "), f.mean, seed_interval, episode_text, auc.mean, auc.std);
}

void write_task_figure(const std::string& title, const TaskResults& task, const std::string& path) {
  std::vector<RunCurve> curves;
  for (const auto& [label, seeds] : task.by_system)
    for (const auto& [seed, r] : seeds) {
      RunCurve c{r->system + "-s" + std::to_string(seed), label, {}, {}};
      for (const auto& p : r->curve) {
        c.steps.push_back(static_cast<double>(p.env_steps));
        c.values.push_back(p.success);
      }
      if (!c.steps.empty()) curves.push_back(std::move(c));
    }
  if (curves.empty()) return;
  PlotOptions options;
  options.title = title;
  write_curves_png(aggregate_curves(curves), options, path);
}

std::string task_section(const SweepPlan& plan, size_t t, const std::vector<RunResult>& results,
                         const ReportOptions& options) {
  const auto& task_name = plan.tasks[t];
  const auto task = select_task(plan, t, results);
  std::ostringstream out;
  out << fmt::format("\n## {}: {} env steps, final evaluation {} episodes\n\n", task_name, per_task(plan.env_steps, t),
                     plan.final_episodes);
  out << "| system | seeds | final success (mean +- std) | per seed: final [95% Wilson] | AUC (mean +- std) | minutes / run | commit |\n";
  out << "|---|---|---|---|---|---|---|\n";
  for (const auto& text : plan.systems) {
    const auto label = parse_system(text).label;
    const auto found = task.by_system.find(label);
    if (found == task.by_system.end()) out << fmt::format("| {} | 0/{} | | | | | |\n", label, plan.seeds.size());
    else out << system_row(label, found->second, plan.seeds.size());
  }
  if (!plan.pairs.empty()) out << "\n";
  for (const auto& pair : plan.pairs) {
    std::istringstream words(pair);
    std::string a, b;
    words >> a >> b;
    out << pair_line(a, b, task);
  }
  for (const auto& note : task.notes) out << "- " << note << "\n";
  if (!options.figures_dir.empty()) {
    // Named by the plan, not the study: two plans may share a study's store (lift-expo-bf16).
    const auto stem = options.plan_path.empty() ? plan.study : fs::path(options.plan_path).stem().string();
    const auto name = fmt::format("{}-{}.png", stem, task_name);
    fs::create_directories(options.figures_dir);
    write_task_figure(fmt::format("{}: {} (mean +- 1 std over seeds)", plan.study, task_name), task,
                      (fs::path(options.figures_dir) / name).string());
    if (!task.by_system.empty())
      out << fmt::format("\n![{} {}]({})\n", plan.study, task_name,
                         (fs::path(options.figures_link.empty() ? options.figures_dir : options.figures_link) / name).string());
  }
  return out.str();
}

}  // namespace

std::string report_markdown(const SweepPlan& plan, const std::vector<RunResult>& results, const ReportOptions& options) {
  const size_t cells = plan.tasks.size() * plan.systems.size() * plan.seeds.size();
  std::ostringstream out;
  out << fmt::format("# Study {}\n\nGenerated by `qwm report --plan {}` from the results store ({} records for {} "
                     "cells). AUC: the mean of the {}-point training evaluation curve ({} episodes each); final: {} "
                     "episodes from seed {}, the same episodes for every system and seed.\n",
                     plan.study, options.plan_path, results.size(), cells, plan.eval_points, plan.eval_episodes,
                     plan.final_episodes, plan.final_seed);
  for (size_t t = 0; t < plan.tasks.size(); ++t) out << task_section(plan, t, results, options);
  return out.str();
}

}  // namespace qwm::results
