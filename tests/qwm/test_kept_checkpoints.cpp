// train.keep_checkpoints (qwm/run/kept_checkpoints.h, docs/training.md "Kept checkpoints"): on a run
// session whose evaluations score as scripted, best.pt is the highest evaluation (the earliest of
// ties), every_eval keeps each one, a resume undoes what was kept after its checkpoint; on a tiny
// reach-toy run, the kept agents load through --checkpoint and evaluate as they did when kept.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "error_of.h"
#include "qwm/learning_curves.h"  // read_metrics
#include "qwm/reach_demos.h"
#include "qwm/run/run_session.h"
#include "qwm/trainer.h"
#include "reach_toy_config.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

RunConfig session_config(const std::string& name, KeepCheckpoints keep) {
  RunConfig config;
  config.runs_dir = (fs::path(::testing::TempDir()) / "qwm_kept_checkpoints").string();
  config.name = name;
  fs::remove_all(fs::path(config.runs_dir) / name);
  config.train.env_steps = 40;
  config.train.checkpoint_every = 10;
  config.train.log_every = 5;
  config.train.eval_every = 5;
  config.train.progress = false;
  config.train.keep_checkpoints = keep;
  return config;
}

// Steps the session to `to`, an episode ending every 5 steps; the evaluation at step s scores
// success[s], and the agent it keeps is the tensor "agent/step" = s.
void step_to(RunSession& session, int64_t to, const std::map<int64_t, double>& success) {
  while (session.env_steps() < to) {
    session.count_env_step();
    if (session.env_steps() % 5 == 0) session.episode_ended(true);
    session.after_steps(session.env_steps() - 1, {}, [&] {
      EvalResult result;
      result.success_rate = success.at(session.env_steps());
      session.record_eval(result, [&](torch::serialize::OutputArchive& archive) {
        archive.write("agent/step", torch::tensor(session.env_steps()));
      });
    });
  }
}

const RunSession::WriteBody kNoBody = [](torch::serialize::OutputArchive&) {};

int64_t kept_step(const std::string& run_dir, const std::string& which) {
  int64_t step = -1;
  load_run_checkpoint(run_dir, RunKind::State, [&](torch::serialize::InputArchive& archive) {
    torch::Tensor value;
    archive.read("agent/step", value);
    step = value.item<int64_t>();
  }, which);
  return step;
}

// The scores of the evaluations at 5, 10, ..., 40: the best is 0.6, first at 15.
const std::map<int64_t, double> kScores{{5, 0.2}, {10, 0.4}, {15, 0.6}, {20, 0.5},
                                        {25, 0.6}, {30, 0.1}, {35, 0.6}, {40, 0.3}};

TEST(KeptCheckpoints, BestIsTheHighestEvaluationAndTheEarliestOfTies) {
  const auto config = session_config("best", KeepCheckpoints::Both);
  RunSession session(config, RunKind::State);
  session.open(false, [](auto&) {});
  step_to(session, 40, kScores);
  session.finish([] {}, kNoBody);
  const auto dir = session.run_dir();
  EXPECT_EQ(kept_step(dir, "best"), 15);
  const auto best = read_kept_evaluation(run_checkpoint_path(dir, "best"));
  ASSERT_TRUE(best.has_value());
  EXPECT_EQ(best->env_steps, 15);
  EXPECT_DOUBLE_EQ(best->success, 0.6);
  for (const auto& [step, score] : kScores) {
    EXPECT_EQ(kept_step(dir, "eval-" + std::to_string(step)), step);
    EXPECT_DOUBLE_EQ(read_kept_evaluation(run_checkpoint_path(dir, "eval-" + std::to_string(step)))->success, score);
  }
  EXPECT_EQ(run_checkpoint_names(dir), (std::vector<std::string>{"latest", "best", "eval-5", "eval-10", "eval-15",
                                                                   "eval-20", "eval-25", "eval-30", "eval-35", "eval-40"}));
  EXPECT_FALSE(fs::exists(run_checkpoint_path(dir, "best-before")));
}

TEST(KeptCheckpoints, NoneKeepsNothingAndEveryEvalNoBest) {
  for (auto keep : {KeepCheckpoints::None, KeepCheckpoints::EveryEval, KeepCheckpoints::Best}) {
    const auto config = session_config("only_" + to_string(keep), keep);
    RunSession session(config, RunKind::State);
    session.open(false, [](auto&) {});
    step_to(session, 40, kScores);
    session.finish([] {}, kNoBody);
    const auto names = run_checkpoint_names(session.run_dir());
    EXPECT_EQ(names.size(), keep == KeepCheckpoints::None ? 1u : keep == KeepCheckpoints::Best ? 2u : 9u) << to_string(keep);
    EXPECT_EQ(std::count(names.begin(), names.end(), "best"), keep == KeepCheckpoints::Best ? 1 : 0);
  }
}

TEST(KeptCheckpoints, AResumeUndoesWhatWasKeptAfterItsCheckpoint) {
  // A run checkpointed at 10 goes on to 20 (a new best at 15), dies, and resumes from 10: eval-15
  // and eval-20 are gone and best.pt is the best as of 10 again (0.4 at 10); the resumed run then
  // scores 0.3 at 15, 0.2 at 20, so best stays at 10 (the first run's 15 never happened to it).
  const auto config = session_config("resume", KeepCheckpoints::Both);
  std::string dir;
  {
    RunSession session(config, RunKind::State);
    session.open(false, [](auto&) {});
    step_to(session, 10, kScores);
    session.checkpoint(kNoBody);
    step_to(session, 20, kScores);
    dir = session.run_dir();
    EXPECT_EQ(kept_step(dir, "best"), 15);
    EXPECT_TRUE(fs::exists(run_checkpoint_path(dir, "best-before")));  // the best as of latest.pt
  }
  RunSession resumed(config, RunKind::State);
  resumed.open(true, [](auto&) {});
  EXPECT_EQ(kept_step(dir, "best"), 10);
  EXPECT_FALSE(fs::exists(run_checkpoint_path(dir, "eval-15")));
  EXPECT_FALSE(fs::exists(run_checkpoint_path(dir, "best-before")));
  step_to(resumed, 20, {{15, 0.3}, {20, 0.2}});
  EXPECT_EQ(kept_step(dir, "best"), 10);
  step_to(resumed, 25, {{25, 0.45}});
  EXPECT_EQ(kept_step(dir, "best"), 25);
  // A first best after the checkpoint that dies with the run leaves no best at all on resume.
  const auto fresh = session_config("resume_fresh", KeepCheckpoints::Best);
  {
    RunSession session(fresh, RunKind::State);
    session.open(false, [](auto&) {});
    step_to(session, 4, kScores);
    session.checkpoint(kNoBody);
    step_to(session, 5, kScores);
    dir = session.run_dir();
  }
  RunSession again(fresh, RunKind::State);
  again.open(true, [](auto&) {});
  EXPECT_FALSE(fs::exists(run_checkpoint_path(dir, "best")));
}

TEST(KeptCheckpoints, BadNamesAndMissingFilesAreOneLineErrors) {
  EXPECT_THROW(check_checkpoint_name("eval-"), std::invalid_argument);
  EXPECT_THROW(check_checkpoint_name("eval-4k"), std::invalid_argument);
  EXPECT_THROW(check_checkpoint_name("best-before"), std::invalid_argument);
  EXPECT_NO_THROW(check_checkpoint_name("eval-4000"));
  const auto config = session_config("missing", KeepCheckpoints::None);
  RunSession session(config, RunKind::State);
  session.open(false, [](auto&) {});
  step_to(session, 10, kScores);
  session.finish([] {}, kNoBody);
  const auto error = test_util::error_of([&] { kept_step(session.run_dir(), "best"); });
  EXPECT_NE(error.find("has no checkpoint best"), std::string::npos) << error;
  EXPECT_NE(error.find("it has latest"), std::string::npos) << error;
  EXPECT_EQ(error.find('\n'), std::string::npos);
}

TEST(KeptCheckpoints, ATinyRunsKeptAgentsLoadAndEvaluateAsTheyDidWhenKept) {
  auto config = reach_toy_config("kept", "qwm_kept_runs");
  config.train.env_steps = 400;
  config.train.start_steps = 50;
  config.train.eval_every = 100;
  config.train.eval_episodes = 6;
  config.train.checkpoint_every = 200;
  config.train.keep_checkpoints = KeepCheckpoints::Both;
  TrainOptions options;
  options.demos = reach_expert_demos(5, 100).transitions;
  const auto summary = train(config, options);
  std::map<int64_t, double> recorded;  // eval_success_rate rows of metrics.csv
  for (const auto& row : read_metrics(summary.run_dir))
    if (row.metric == "eval_success_rate") recorded[row.env_steps] = row.value;
  ASSERT_EQ(recorded.size(), 4u);
  int64_t best_step = -1;
  for (const auto& [step, success] : recorded)
    if (best_step < 0 || success > recorded[best_step]) best_step = step;
  EvalRunOptions eval;
  eval.eval.episodes = static_cast<int>(config.train.eval_episodes);
  eval.eval.parallel = static_cast<int>(config.train.eval_parallel);
  for (const auto& [step, success] : recorded) {
    eval.checkpoint = "eval-" + std::to_string(step);
    EXPECT_DOUBLE_EQ(evaluate_run(summary.run_dir, eval).success_rate, success) << eval.checkpoint;
  }
  const auto best = read_kept_evaluation(run_checkpoint_path(summary.run_dir, "best"));
  ASSERT_TRUE(best.has_value());
  EXPECT_EQ(best->env_steps, best_step);
  EXPECT_DOUBLE_EQ(best->success, recorded[best_step]);
  eval.checkpoint = "best";
  EXPECT_DOUBLE_EQ(evaluate_run(summary.run_dir, eval).success_rate, recorded[best_step]);
  EXPECT_NO_THROW(load_run_agent(summary.run_dir, {}, "best"));
  EXPECT_THROW(load_run_agent(summary.run_dir, {}, "eval-150"), std::runtime_error);
  EXPECT_THROW(load_run_agent(summary.run_dir, {}, "worst"), std::invalid_argument);
}

}  // namespace
}  // namespace qwm
