// The results store, sweep plans and reports (docs/results.md, "The results store"): records
// round-trip and refuse damage, plans expand into the cells `qwm sweep` runs, and a report on a
// hand-made store gives the numbers worked out by hand.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "qwm/config.h"
#include "qwm/results/report.h"
#include "qwm/results/result_store.h"
#include "qwm/results/sweep_plan.h"

namespace fs = std::filesystem;

namespace qwm::results {
namespace {

fs::path fresh_folder(const std::string& name) {
  const auto dir = fs::temp_directory_path() / "qwm_results_test" / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

// A record whose final evaluation has `successes` of `episodes`, the first ones succeeding.
RunResult record(const std::string& system, int64_t seed, int successes, std::vector<double> curve,
                 const std::string& commit = "0123456789abcdef", int episodes = 10) {
  RunResult r;
  r.study = "toy";
  r.task = "lift";
  r.system = system;
  r.seed = seed;
  r.commit = commit;
  r.config = "task: lift\n";
  r.data = {"data/lift_ph.hdf5", "fnv1a64:00000000000000aa"};
  r.env_steps = 600;
  for (size_t i = 0; i < curve.size(); ++i) r.curve.push_back({static_cast<int64_t>(100 * (i + 1)), curve[i], 20});
  auto& e = r.final_eval.result;
  e.episodes = episodes;
  e.successes = successes;
  e.success_rate = static_cast<double>(successes) / episodes;
  e.episode_success.assign(static_cast<size_t>(episodes), 0);
  std::fill_n(e.episode_success.begin(), successes, 1);
  r.final_eval.seed = 7;
  r.wall_seconds = 120;
  r.finished_at = "2026-12-22T05:00:00Z";
  r.host = "test";
  return r;
}

SweepPlan toy_plan() {
  SweepPlan plan;
  plan.study = "toy";
  plan.tasks = {"lift"};
  plan.env_steps = {600};
  plan.minutes = {1};
  plan.systems = {"expo", "qwm-expo"};
  plan.seeds = {0, 1, 2};
  plan.final_episodes = 10;
  plan.pairs = {"qwm-expo expo"};
  return plan;
}

TEST(ResultStore, ARecordRoundTripsThroughItsFileAtItsPlace) {
  const auto store = fresh_folder("round_trip");
  const auto path = result_path(store.string(), "toy", "lift", "qwm-expo", 2);
  EXPECT_EQ(fs::path(path), store / "toy" / "lift" / "qwm-expo" / "s2.json");
  auto written = record("qwm-expo", 2, 3, {0.1, 0.4});
  written.world_model = {"runs/toy/wm.pt", "fnv1a64:0000000000000001"};
  written.load_mean = 1.5;
  written.load_max = 2.25;
  write_result(path, written);
  EXPECT_TRUE(has_result(path));
  const auto read = read_result(path);
  EXPECT_EQ(read.system, "qwm-expo");
  EXPECT_EQ(read.seed, 2);
  EXPECT_EQ(read.world_model.checksum, "fnv1a64:0000000000000001");
  ASSERT_EQ(read.curve.size(), 2u);
  EXPECT_EQ(read.curve[1].env_steps, 200);
  EXPECT_DOUBLE_EQ(read.curve[1].success, 0.4);
  EXPECT_EQ(read.final_eval.result.episode_success, written.final_eval.result.episode_success);
  EXPECT_DOUBLE_EQ(read.load_max, 2.25);
  EXPECT_EQ(to_json_text(read), to_json_text(written));
  ASSERT_EQ(read_study(store.string(), "toy").size(), 1u);
  EXPECT_FALSE(has_result((store / "toy" / "none.json").string()));
}

TEST(ResultStore, ADamagedRecordIsOneLineNamingTheFileAndTheField) {
  const auto good = to_json_text(record("expo", 0, 3, {0.5}));
  auto expect_error = [](const std::string& text, const std::string& words) {
    try {
      from_json_text(text, "results/x.json");
      FAIL() << "accepted: " << words;
    } catch (const std::runtime_error& e) {
      const std::string message = e.what();
      EXPECT_NE(message.find("results/x.json"), std::string::npos) << message;
      EXPECT_NE(message.find(words), std::string::npos) << message;
      EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    }
  };
  expect_error(good.substr(0, good.size() / 2), "not a JSON result");
  auto no_commit = good;
  no_commit.replace(no_commit.find("\"commit\""), 8, "\"commits\"");
  expect_error(no_commit, "'commit'");
  auto wrong_count = good;  // 3 successes recorded, 4 outcomes of 1
  wrong_count.replace(wrong_count.find("\"successes\": 3"), 14, "\"successes\": 4");
  expect_error(wrong_count, "episode_success");
  // A damaged file in the store is an error, not a cell to run again.
  const auto store = fresh_folder("damaged");
  const auto path = result_path(store.string(), "toy", "lift", "expo", 0);
  fs::create_directories(fs::path(path).parent_path());
  std::ofstream(path) << good.substr(0, 40);
  EXPECT_THROW(has_result(path), std::runtime_error);
}

TEST(ResultStore, WallTimeAddsTheSegmentsOfAResumedRun) {
  const auto run = fresh_folder("wall");
  // First process: 100 s at step 200; killed, resumed from step 200: its clock starts again.
  std::ofstream(run / "metrics.csv") << "env_steps,metric,value\n100,wall_seconds,50\n200,wall_seconds,100\n"
                                        "200,eval_success_rate,0.25\n300,wall_seconds,30\n400,wall_seconds,70\n"
                                        "400,eval_success_rate,0.75\n";
  EXPECT_DOUBLE_EQ(training_wall_seconds(run.string()), 170);
  const auto curve = read_eval_curve(run.string(), 20);
  ASSERT_EQ(curve.size(), 2u);
  EXPECT_EQ(curve[1].env_steps, 400);
  EXPECT_DOUBLE_EQ(curve[1].success, 0.75);
  EXPECT_EQ(curve[1].episodes, 20);
}

TEST(ResultStore, ChecksumsTellFilesApart) {
  const auto dir = fresh_folder("checksum");
  std::ofstream(dir / "a") << "demos";
  std::ofstream(dir / "b") << "demos!";
  EXPECT_EQ(file_checksum((dir / "a").string()), text_checksum("demos"));
  EXPECT_NE(file_checksum((dir / "a").string()), file_checksum((dir / "b").string()));
  EXPECT_EQ(text_checksum(""), "fnv1a64:cbf29ce484222325");  // FNV-1a's offset basis
  EXPECT_THROW(file_checksum((dir / "missing").string()), std::runtime_error);
}

TEST(SweepPlan, ExpandsSeedMajorIntoTheCellsSweepRuns) {
  auto plan = toy_plan();
  plan.systems = {"expo", "configs/reach1d/{task}.yaml search.depth=4 as=deep"};
  plan.configs = {"configs/profiles/cpu.yaml"};
  plan.seeds = {0, 1};
  const auto cells = expand_plan(plan, "runs");
  ASSERT_EQ(cells.size(), 4u);
  EXPECT_EQ(cells[0].system, "expo");
  EXPECT_EQ(cells[1].system, "deep");
  EXPECT_EQ(cells[2].seed, 1);  // every system of seed 0 first
  EXPECT_EQ(cells[0].config_files, (std::vector<std::string>{"configs/expo/lift.yaml", "configs/profiles/cpu.yaml"}));
  EXPECT_EQ(cells[1].config_files.front(), "configs/reach1d/lift.yaml");
  SystemSpec odd{"odd", "x/{task}.yaml", {}};
  EXPECT_EQ(odd.config_file("{task}"), "x/{task}.yaml");  // a task named like the pattern is put in once
  EXPECT_EQ(fs::path(cells[3].run_dir), fs::path("runs/toy/deep-lift-s1"));
  const auto& o = cells[1].overrides;
  EXPECT_NE(std::find(o.begin(), o.end(), "train.eval_every=100"), o.end());  // 600 / 6 points
  EXPECT_NE(std::find(o.begin(), o.end(), "seed=0"), o.end());
  EXPECT_EQ(o.back(), "search.depth=4");  // the system's own overrides come last
}

TEST(SweepPlan, RefusesPlansThatCannotRun) {
  const auto dir = fresh_folder("plans");
  auto expect_refused = [&](const std::string& yaml, const std::string& words) {
    const auto path = dir / "plan.yaml";
    std::ofstream(path) << yaml;
    try {
      load_plan(path.string());
      FAIL() << "accepted: " << yaml;
    } catch (const config::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
    }
  };
  const std::string base = "study: s\ntasks: [lift, can]\nminutes: [10]\nseeds: [0]\n";
  expect_refused(base + "systems: [expo]\nenv_steps: [600, 700]\n", "not a multiple of eval_points");
  expect_refused(base + "systems: [expo]\nenv_steps: [600, 600, 600]\n", "one per task");
  expect_refused(base + "systems: [expo]\nenv_steps: [600]\npairs: [\"expo rlpd\"]\n", "'rlpd' is not a system");
  expect_refused(base + "systems: [\"expo search.depth=2\"]\nenv_steps: [600]\n", "as=<label>");
  expect_refused(base + "systems: [expo]\nenv_step: [600]\n", "env_steps");  // the nearest key
  expect_refused("study: a/b\ntasks: [lift]\nsystems: [expo]\nenv_steps: [6]\nminutes: [1]\n", "without '/'");
  expect_refused(base + "systems: [expo, \"rlpd as=expo\"]\nenv_steps: [600]\n", "'expo' is listed twice");
  expect_refused("study: s\ntasks: [lift, lift]\nsystems: [expo]\nenv_steps: [6]\nminutes: [1]\n", "listed twice");
  std::string many_seeds = "seeds: [0";
  for (int seed = 1; seed < 4000; ++seed) many_seeds += "," + std::to_string(seed);  // x 26 systems
  expect_refused("study: s\ntasks: [lift]\nsystems: [a, b, c, d, e, f, g, h, i, j, k, l, m, n, o, p, q, r, s, t, u, v, w, x, "
                 "y, z]\nenv_steps: [6]\nminutes: [1]\n" + many_seeds + "]\n", "more than 100000");
  EXPECT_THROW(load_plan((dir / "missing.yaml").string()), config::ConfigError);
}

TEST(Report, TablesFromAHandMadeStoreGiveTheNumbersByHand) {
  const auto plan = toy_plan();
  // expo: finals 0.2, 0.4, 0.6 (mean 0.4, std 0.2); qwm-expo: 0.5, 0.5, 0.8 (mean 0.6, std 0.173).
  // Curves of two points at 100 and 200: AUC = their mean.
  std::vector<RunResult> store = {record("expo", 0, 2, {0.0, 0.2}), record("expo", 1, 4, {0.2, 0.4}),
                                  record("expo", 2, 6, {0.4, 0.6}), record("qwm-expo", 0, 5, {0.2, 0.4}),
                                  record("qwm-expo", 1, 5, {0.2, 0.4}), record("qwm-expo", 2, 8, {0.6, 0.8})};
  const auto md = report_markdown(plan, store, {});
  EXPECT_NE(md.find("| expo | 3/3 | 0.400 +- 0.200 | s0 0.20"), std::string::npos) << md;
  EXPECT_NE(md.find("| 0.300 +- 0.200 | 2 | 0123456 |"), std::string::npos) << md;  // AUC 0.1, 0.3, 0.5; 120 s
  EXPECT_NE(md.find("| qwm-expo | 3/3 | 0.600 +- 0.173"), std::string::npos) << md;
  // Differences per seed +0.3, +0.1, +0.2: mean 0.2, std 0.1, t(2) = 4.303: [-0.048, +0.448].
  EXPECT_NE(md.find("s0 +0.30, s1 +0.10, s2 +0.20): final +0.200, 95% t interval over seeds [-0.048, +0.448]"),
            std::string::npos) << md;
  // Episode pairs: qwm-expo wins 3 + 1 + 2 = 6 episodes that expo loses, never the reverse.
  EXPECT_NE(md.find("episode-paired over 30 episodes +0.200"), std::string::npos) << md;
  EXPECT_NE(md.find("(only qwm-expo 6, only expo 0)"), std::string::npos) << md;
}

TEST(Report, SaysWhatDoesNotMatchInsteadOfMixingIt) {
  const auto plan = toy_plan();
  auto other_budget = record("expo", 1, 9, {0.9, 0.9});
  other_budget.env_steps = 1200;
  auto other_demos = record("qwm-expo", 0, 5, {0.2, 0.4}, "fedcba9876543210+dirty");
  other_demos.data.checksum = "fnv1a64:00000000000000bb";
  std::vector<RunResult> store = {record("expo", 0, 2, {0.0, 0.2}), other_budget, other_demos,
                                  record("qwm-expo", 1, 5, {0.2, 0.4})};
  const auto md = report_markdown(plan, store, {});
  EXPECT_NE(md.find("left out expo s1: 1200 env steps"), std::string::npos) << md;
  EXPECT_NE(md.find("| expo | 1/3 | 0.200"), std::string::npos) << md;  // s1 is not in the row
  EXPECT_NE(md.find("**the runs read different demo files**"), std::string::npos) << md;
  EXPECT_NE(md.find("**mixed**: 0123456, fedcba9+dirty"), std::string::npos) << md;
  EXPECT_NE(md.find("over 1 seeds (s0 +0.30): final +0.300, one seed: no interval"), std::string::npos) << md;
}

TEST(Report, StudentQuantiles) {
  EXPECT_DOUBLE_EQ(t_quantile_975(1), 12.706);
  EXPECT_DOUBLE_EQ(t_quantile_975(4), 2.776);
  EXPECT_NEAR(t_quantile_975(20), 2.086, 2e-3);
  EXPECT_NEAR(t_quantile_975(100), 1.984, 2e-3);
  EXPECT_THROW(t_quantile_975(0), std::invalid_argument);
}

}  // namespace
}  // namespace qwm::results
