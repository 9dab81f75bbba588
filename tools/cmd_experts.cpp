// `qwm experts eval`: runs a scripted expert for N seeded episodes and reports its success rate
// (95 % Wilson interval) and episode lengths. Long runs: keep them out of ctest.
#include <fmt/format.h>
#include <fmt/ranges.h>

#include <iostream>
#include <map>
#include <nlohmann/json.hpp>

#include "envs/experts/expert.h"
#include "tools/command_registry.h"

namespace {

struct ExpertsEvalOptions {
  std::string task;
  std::string quality = "ph";
  int episodes = 50;
  uint64_t seed = 0;
  bool json = false;
  bool per_episode = false;
};

void run_experts_eval(const ExpertsEvalOptions& o) {
  const auto eval = qwm::envs::evaluate_expert(o.task, o.quality, o.episodes, o.seed);
  std::map<std::string, std::pair<int, int>> by_tag;  // tag -> (successes, episodes)
  for (const auto& e : eval.per_episode) {
    auto& counts = by_tag[e.tag];
    counts.first += e.success ? 1 : 0;
    counts.second += 1;
  }
  if (o.json) {
    nlohmann::json out = {{"task", eval.task},
                          {"quality", eval.quality},
                          {"episodes", eval.episodes},
                          {"seed", o.seed},
                          {"successes", eval.successes},
                          {"success_rate", eval.success_rate},
                          {"wilson95", {eval.wilson_low, eval.wilson_high}},
                          {"mean_length", eval.mean_length},
                          {"mean_success_length", eval.mean_success_length},
                          {"mean_retries", eval.mean_retries},
                          {"unstable", eval.unstable}};
    for (const auto& [tag, counts] : by_tag) out["by_tag"][tag] = {{"successes", counts.first}, {"episodes", counts.second}};
    if (o.per_episode) {
      for (size_t i = 0; i < eval.per_episode.size(); ++i) {
        const auto& e = eval.per_episode[i];
        out["per_episode"].push_back({{"seed", o.seed + i}, {"success", e.success}, {"length", e.length},
                                      {"retries", e.retries}, {"tag", e.tag}, {"final_phase", e.final_phase},
                                      {"unstable", e.unstable}});
      }
    }
    std::cout << out.dump(2) << "\n";
    return;
  }
  std::cout << fmt::format("experts eval: task {} quality {} episodes {} seeds {}..{}\n", eval.task, eval.quality,
                           eval.episodes, o.seed, o.seed + eval.episodes - 1);
  std::cout << fmt::format("success {}/{} = {:.1f} % (95 % Wilson interval {:.1f} - {:.1f} %)\n", eval.successes,
                           eval.episodes, 100 * eval.success_rate, 100 * eval.wilson_low, 100 * eval.wilson_high);
  std::cout << fmt::format("mean episode length {:.1f} steps (successful episodes: {:.1f}); mean retries {:.2f}; "
                           "unstable episodes {}\n",
                           eval.mean_length, eval.mean_success_length, eval.mean_retries, eval.unstable);
  for (const auto& [tag, counts] : by_tag)
    std::cout << fmt::format("  {:>6}: {}/{} successful\n", tag, counts.first, counts.second);
  if (o.per_episode) {
    for (size_t i = 0; i < eval.per_episode.size(); ++i) {
      const auto& e = eval.per_episode[i];
      std::cout << fmt::format("  seed {:>4} {:>6} {:>7} length {:>4} retries {} phase {}{}\n", o.seed + i, e.tag,
                               e.success ? "success" : "fail", e.length, e.retries, e.final_phase,
                               e.unstable ? " (unstable)" : "");
    }
  }
}

qwm::cli::Command experts_eval_command(
    "experts eval", "run a scripted expert demonstrator for N seeded episodes and report its success rate",
    [](CLI::App& cmd) {
      auto options = std::make_shared<ExpertsEvalOptions>();
      cmd.add_option("--task", options->task, fmt::format("{}", fmt::join(qwm::envs::expert_tasks(), " | ")))->required();
      cmd.add_option("--quality", options->quality, "ph (proficient) | mh (mixed skill, tagged worse/okay/better)")
          ->capture_default_str();
      cmd.add_option("--episodes", options->episodes, "episodes; episode i uses seed S + i")
          ->check(CLI::Range(1, 100000))
          ->capture_default_str();
      cmd.add_option("--seed", options->seed, "first seed")->capture_default_str();
      cmd.add_flag("--json", options->json, "print one JSON object instead of text");
      cmd.add_flag("--per-episode", options->per_episode, "also list every episode (seed, tag, outcome, length)");
      cmd.callback([options] { run_experts_eval(*options); });
    });

}  // namespace
