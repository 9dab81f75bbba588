// `qwm diagnose`: every decision of a run's checkpoint over evaluation episodes, with what the
// search saw and what really happened (qwm/diagnostics.h, docs/search.md "When the search hurts").
#include <fmt/format.h>

#include <cmath>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>

#include "models/atomic_file.h"
#include "qwm/diagnostics.h"
#include "qwm/diagnostics_tree.h"
#include "qwm/ranking_quality.h"
#include "tools/command_registry.h"

namespace {

struct DiagnoseCommand {
  std::string run, out, search = "on";
  std::vector<std::string> overrides;
  qwm::DiagnoseOptions options;
  bool ranking = false, tree = false;
  qwm::RankingOptions ranking_options;
  qwm::TreeDiagnoseOptions tree_options;
  std::string checkpoint = "latest";
};

// --tree: the tree of one decision (tree.json, tree.png; docs/search.md "The tree of one decision").
void run_tree(const DiagnoseCommand& o) {
  if (o.search == "off") throw std::invalid_argument("--tree draws the search's tree: it cannot take --search off");
  auto options = o.tree_options;
  options.seed = o.options.eval.seed;
  options.checkpoint = o.checkpoint;
  const auto diagnosis = qwm::diagnose_tree_of_run(o.run, o.overrides, options);
  qwm::write_tree_diagnosis(diagnosis, o.out);
  const auto& tree = diagnosis.tree;
  const auto& chosen = tree.nodes.at(static_cast<size_t>(1 + tree.chosen_root));
  fmt::print("step {} of the episode of seed {}: {} nodes (N {} K {} D {} J {}); root action {} chosen, score {:.6g}\n",
             diagnosis.step, diagnosis.seed, tree.nodes.size(), tree.params.n, tree.params.k, tree.params.depth,
             tree.params.beam, tree.chosen_root, chosen.backed_up.value_or(std::nan("")));
  fmt::print("wrote {}/tree.json, tree.png\n", o.out);
}

// --ranking: the world model's ranking of root candidates against the simulator's (ranking.json).
void run_ranking(const DiagnoseCommand& o) {
  auto options = o.ranking_options;
  options.seed = o.options.eval.seed;
  options.checkpoint = o.checkpoint;
  const auto report = qwm::ranking_of_run(o.run, o.overrides, options);
  const auto json = report.to_json();
  std::filesystem::create_directories(o.out);
  qwm::write_file_atomically((std::filesystem::path(o.out) / "ranking.json").string(), json.dump(2) + "\n");
  fmt::print("{} states ({} tied): Spearman of V(s1) model vs simulator {:.3f} (critic alone, depth 0: {:.3f}); "
             "top-1 {:.3f}; regret {:.4f}; difference error {:.4f} against a true spread of {:.4f}; one-step MSE "
             "{:.3g} against copying {:.3g}\n",
             report.states, report.tied_states, report.spearman, report.depth0_spearman, report.top1, report.regret,
             report.difference_error, report.true_spread, report.model_mse, report.copy_mse);
  if (options.rollouts > 0)
    fmt::print("returns ({} rollouts per candidate): {} states whose candidates' returns differ; Spearman with the return "
               "of the critic alone {:.3f}, of V(s1) under the simulator {:.3f}, under the model {:.3f}; return lost "
               "by the critic's choice {:.4f} (mean return {:.4f}); the returns' split-half Spearman {:.3f}\n",
               options.rollouts, report.return_states, report.critic_return_spearman, report.oracle_return_spearman,
               report.model_return_spearman, report.critic_return_regret, report.mean_return,
               report.return_split_spearman);
  if (options.rollouts > 0 && options.candidate_noise > 0)
    fmt::print("candidates on a noise ladder up to std {}: Spearman of the return with less noise {:.3f}\n",
               options.candidate_noise, report.noise_return_spearman);
  fmt::print("wrote {}/ranking.json\n", o.out);
}

qwm::cli::Command diagnose_command(
    "diagnose",
    "per-decision search diagnostics of a run: qwm diagnose --run DIR --out DIR [--episodes 20] [--search on|off] "
    "[--tree --seed S --step T] [--checkpoint latest|best|eval-N]",
    [](CLI::App& cmd) {
      auto o = std::make_shared<DiagnoseCommand>();
      o->options.eval.episodes = 20;
      cmd.add_option("--run", o->run, "run folder (runs/<name>)")->required();
      cmd.add_option("--out", o->out, "folder for summary.json, decisions.jsonl and margin.png")->required();
      cmd.add_option("--episodes", o->options.eval.episodes, "episodes (fixed seeds, as qwm eval)")
          ->check(CLI::Range(1, 100000));
      cmd.add_option("--parallel", o->options.eval.parallel, "episodes stepped together")->check(CLI::Range(1, 1000));
      cmd.add_option("--seed", o->options.eval.seed, "first episode seed");
      cmd.add_option("--search", o->search, "on (default) | off: diagnose the policy alone")
          ->check(CLI::IsMember({"on", "off"}));
      cmd.add_option("--wm-depth", o->options.wm_depth, "world-model error horizons 1..D (0: the search depth)")
          ->check(CLI::Range(0, 64));
      cmd.add_option("--checkpoint", o->checkpoint,
                     "which checkpoint acts: latest (default), best or eval-<env_steps> (train.keep_checkpoints)");
      auto* tree = cmd.add_flag("--tree", o->tree,
                                "instead: the whole tree of one decision, the episode of --seed at --step (tree.json, "
                                "tree.png; docs/search.md \"The tree of one decision\")");
      cmd.add_option("--step", o->tree_options.step, "with --tree: the decision at this env step of the episode (0: the first)")
          ->check(CLI::Range(0, 1000000))
          ->needs(tree);
      cmd.add_flag("--ranking", o->ranking,
                   "instead: how the world model (world_model.kind) ranks root candidates against the simulator "
                   "(ranking.json; docs/search.md \"Ranking quality\")");
      cmd.add_option("--ranking-episodes", o->ranking_options.episodes, "with --ranking: episodes")->check(CLI::Range(1, 10000));
      cmd.add_option("--ranking-every", o->ranking_options.every, "with --ranking: measure every k-th step")->check(CLI::Range(1, 10000));
      cmd.add_option("--rollouts", o->ranking_options.rollouts,
                     "with --ranking: Monte-Carlo rollouts per candidate, the truth the critic is judged by (0: none)")
          ->check(CLI::Range(0, 1000));
      cmd.add_option("--rollout-horizon", o->ranking_options.rollout_horizon, "with --rollouts: env steps of a rollout")
          ->check(CLI::Range(1, 100000));
      cmd.add_option("--candidates", o->ranking_options.candidates, "with --ranking: root candidates (default search.n)")
          ->check(CLI::Range(2, 4096));
      cmd.add_option("--candidate-noise", o->ranking_options.candidate_noise,
                     "with --ranking: candidate i gets Gaussian noise of std x * i / (N - 1), clamped to [-1, 1] (0: none)")
          ->check(CLI::Range(0.0, 10.0));
      cmd.add_option("overrides", o->overrides, "key=value overrides of the run's config");
      cmd.callback([o] {
        if (o->ranking && o->tree) throw std::invalid_argument("--tree and --ranking are two diagnoses: run them apart");
        if (o->tree) return run_tree(*o);
        if (o->ranking) return run_ranking(*o);
        o->options.checkpoint = o->checkpoint;
        const auto report = qwm::diagnose_run(o->run, o->search, o->overrides, o->options);
        qwm::write_diagnosis(report, o->options, o->out);
        const auto summary = report.summary(o->options);
        fmt::print("success {}/{} = {:.3f}; {} decisions, override rate {:.3f}; overestimation on overrides {:.3f}, "
                   "on kept {:.3f}\n",
                   report.eval.successes, report.eval.episodes, report.eval.success_rate,
                   summary["decisions"].get<size_t>(), summary["override_rate"].get<double>(),
                   summary["overestimation"]["overrides"].get<double>(), summary["overestimation"]["kept"].get<double>());
        for (const auto& flag : summary["flags"]) fmt::print("flag: {}\n", flag.get<std::string>());
        fmt::print("wrote {}/summary.json, decisions.jsonl, margin.png\n", o->out);
      });
    });

}  // namespace
