// `qwm eval`: success rate of a run's checkpoint with a 95 % Wilson interval; with
// --compare-search, search off against search on (one or more --variant settings) over the same
// episode seeds, with the paired difference and its interval.
#include <fmt/format.h>

#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <string>

#include "qwm/evaluator.h"
#include "tools/command_registry.h"

namespace {

nlohmann::json to_json(const qwm::EvalResult& r) {
  return {{"episodes", r.episodes}, {"successes", r.successes}, {"success_rate", r.success_rate},
          {"wilson", {r.wilson_low, r.wilson_high}}, {"mean_length", r.mean_length},
          {"episode_success", r.episode_success}};
}

std::string rate_line(const std::string& label, const qwm::EvalResult& r) {
  return fmt::format("{} success {}/{} = {:.3f} (95% Wilson [{:.3f}, {:.3f}]), mean length {:.1f}", label,
                     r.successes, r.episodes, r.success_rate, r.wilson_low, r.wilson_high, r.mean_length);
}

struct EvalCommand {
  std::string run;
  qwm::EvalRunOptions options;
  bool compare = false, json = false;
  std::vector<std::string> variants;  // each: space-separated key=value overrides
};

void run_compare(const EvalCommand& o) {
  if (!o.options.eval.video_dir.empty())
    throw std::invalid_argument("--video cannot be combined with --compare-search (every arm would write it)");
  std::vector<std::vector<std::string>> variants;
  for (const auto& text : o.variants) {
    std::istringstream words(text);
    std::vector<std::string> overrides;
    for (std::string word; words >> word;) overrides.push_back(word);
    variants.push_back(overrides);
  }
  if (variants.empty()) variants.emplace_back();
  const auto c = qwm::compare_search(o.run, o.options, variants);
  nlohmann::json out{{"run", o.run}, {"off", to_json(c.off)}, {"variants", nlohmann::json::array()}};
  if (!o.json) fmt::print("{}\n", rate_line("search off", c.off));
  for (const auto& v : c.variants) {
    const auto& d = v.difference;
    if (o.json) {
      out["variants"].push_back({{"overrides", v.overrides}, {"searched", v.searched}, {"world_model", v.world_model},
                                 {"planner", v.planner}, {"depth", v.depth}, {"on", to_json(v.on)},
                                 {"difference", d.difference}, {"interval", {d.low, d.high}},
                                 {"table", {{"both", d.both}, {"only_on", d.first_only},
                                            {"only_off", d.second_only}, {"neither", d.neither}}}});
      continue;
    }
    // What searched, so that depth 0 and the world model kinds (docs/search.md "Bounds") read apart.
    const std::string settings = v.overrides.empty() ? "" : fmt::format("[{}] ", fmt::join(v.overrides, " "));
    const std::string label = v.searched ? fmt::format("search on {}({} world model, {} depth {})", settings,
                                                       v.world_model, v.planner, v.depth)
                                         : fmt::format("policy alone [{}]", fmt::join(v.overrides, " "));
    fmt::print("{}\n", rate_line(label, v.on));
    fmt::print("  on - off = {:+.3f} (95% paired interval [{:+.3f}, {:+.3f}]); episodes: both {}, only on {}, only off {}, neither {}\n",
               d.difference, d.low, d.high, d.both, d.first_only, d.second_only, d.neither);
  }
  if (o.json) fmt::print("{}\n", out.dump());
}

qwm::cli::Command eval_command(
    "eval",
    "evaluate a run: qwm eval --run DIR [--episodes 50] [--search on|off | --compare-search [--variant \"k=v ...\"]...] [--json] [--video DIR] [--checkpoint best]",
    [](CLI::App& cmd) {
      auto o = std::make_shared<EvalCommand>();
      cmd.add_option("--run", o->run, "run folder (runs/<name>)")->required();
      cmd.add_option("--episodes", o->options.eval.episodes, "episodes (fixed seeds)")->check(CLI::Range(1, 100000));
      cmd.add_option("--parallel", o->options.eval.parallel, "episodes stepped together")->check(CLI::Range(1, 1000));
      auto search = cmd.add_option("--search", o->options.search, "on | off (default: the run's search.at)")
                        ->check(CLI::IsMember({"on", "off"}));
      auto compare = cmd.add_flag("--compare-search", o->compare,
                                  "search off, then on, over the same episode seeds: both rates, their "
                                  "difference and a 95% paired interval")
                         ->excludes(search);
      cmd.add_option("--variant", o->variants,
                     "with --compare-search: a search setting to compare, as space-separated key=value "
                     "overrides (repeatable; each is compared against the one search-off pass; one with "
                     "search.at=none acts without the search, to pair an acting rule such as expo.act_critic)")
          ->needs(compare)
          ->expected(1)  // one setting per --variant, so that key=value overrides may follow the last one
          ->allow_extra_args(false)
          ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
      cmd.add_flag("--json", o->json, "print one JSON object (per-episode outcomes included)");
      auto* video = cmd.add_option("--video", o->options.eval.video_dir, "write one MP4 per episode into this folder");
      cmd.add_option("--camera", o->options.eval.video_cameras,
                     "with --video: camera (agentview, robot0_eye_in_hand, frontview); repeat for several side by side")
          ->capture_default_str()
          ->needs(video)
          ->expected(1)  // one camera per --camera, so that key=value overrides may follow
          ->allow_extra_args(false)
          ->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
      cmd.add_option("--seed", o->options.eval.seed, "first episode seed");
      cmd.add_option("--checkpoint", o->options.checkpoint,
                     "which checkpoint acts: latest (default), best or eval-<env_steps> (train.keep_checkpoints)");
      cmd.add_option("overrides", o->options.overrides, "key=value overrides of the run's config");
      cmd.callback([o] {
        if (o->compare) return run_compare(*o);
        const auto result = qwm::evaluate_run(o->run, o->options);
        if (o->json) {
          auto out = to_json(result);
          out["run"] = o->run;
          fmt::print("{}\n", out.dump());
        } else {
          fmt::print("{}\n", rate_line("", result).substr(1));
        }
      });
    });

}  // namespace
