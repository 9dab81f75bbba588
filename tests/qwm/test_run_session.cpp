// The run session both online trainers share (qwm/run/run_session.h): the checkpoint schedule,
// the rows and evaluations at their multiples, the end of a run, a resume that restores the
// counters and cuts metrics.csv back, and a new run that leaves nothing when it fails to start.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <string>

#include "qwm/learning_curves.h"  // read_metrics
#include "qwm/run/run_session.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

RunConfig session_config(const std::string& name) {
  RunConfig config;
  config.runs_dir = (fs::path(::testing::TempDir()) / "qwm_run_session").string();
  config.name = name;
  fs::remove_all(fs::path(config.runs_dir) / name);
  config.train.env_steps = 30;
  config.train.checkpoint_every = 10;
  config.train.log_every = 5;
  config.train.eval_every = 15;
  config.train.progress = false;
  return config;
}

const RunSession::WriteBody kNoBody = [](torch::serialize::OutputArchive&) {};
const RunSession::ReadBody kNoRead = [](torch::serialize::InputArchive&) {};

// Steps the session one env step at a time up to `to`, an episode ending every 4 steps.
int step_to(RunSession& session, int64_t to) {
  int evaluations = 0;
  while (session.env_steps() < to) {
    session.count_env_step();
    session.count_updates(2);
    if (session.env_steps() % 4 == 0) session.episode_ended(session.env_steps() % 8 == 0);
    session.after_steps(session.env_steps() - 1, {{"critic_loss", 0.5}}, [&] {
      ++evaluations;
      session.record_eval(EvalResult{}, kNoBody);
    });
  }
  return evaluations;
}

int rows_named(const std::string& run_dir, const std::string& metric) {
  int rows = 0;
  for (const auto& row : read_metrics(run_dir)) rows += row.metric == metric;
  return rows;
}

TEST(RunSession, ACheckpointIsDueOnceEachBoundaryIsCrossed) {
  const auto config = session_config("schedule");
  RunSession session(config, RunKind::State);
  session.open(false, kNoRead);
  step_to(session, 9);
  EXPECT_FALSE(session.checkpoint_due());
  step_to(session, 12);  // crossed 10 in the middle of an episode: due until the trainer writes it
  EXPECT_TRUE(session.checkpoint_due());
  session.checkpoint(kNoBody);
  EXPECT_FALSE(session.checkpoint_due());
  step_to(session, 19);
  EXPECT_FALSE(session.checkpoint_due());
  step_to(session, 20);
  EXPECT_TRUE(session.checkpoint_due());
}

TEST(RunSession, RowsAndEvaluationsComeAtTheirMultiples) {
  const auto config = session_config("rows");
  RunSession session(config, RunKind::State);
  session.open(false, kNoRead);
  EXPECT_EQ(step_to(session, 30), 2);  // 15, 30
  const auto summary = session.finish([] { FAIL() << "eval_every > 0: no final evaluation"; }, kNoBody);
  EXPECT_EQ(rows_named(summary.run_dir, "updates"), 6);  // 5, 10, ..., 30
  EXPECT_EQ(rows_named(summary.run_dir, "eval_success_rate"), 2);
  EXPECT_EQ(summary.env_steps, 30);
  EXPECT_EQ(summary.updates, 60);
  EXPECT_EQ(summary.episodes, 7);
  EXPECT_FALSE(summary.stopped);
  EXPECT_TRUE(summary.last_eval.has_value());
}

TEST(RunSession, EvalEveryZeroEvaluatesOnceAtTheEndUnlessStoppedEarly) {
  auto config = session_config("final_eval");
  config.train.eval_every = 0;
  {
    RunSession session(config, RunKind::State);
    session.open(false, kNoRead);
    step_to(session, 30);
    int evaluations = 0;
    EXPECT_FALSE(session.finish([&] { ++evaluations; }, kNoBody).stopped);
    EXPECT_EQ(evaluations, 1);
  }
  config.name = "stopped";
  fs::remove_all(fs::path(config.runs_dir) / config.name);
  RunSession session(config, RunKind::State);
  session.open(false, kNoRead);
  step_to(session, 12);
  int evaluations = 0;
  EXPECT_TRUE(session.finish([&] { ++evaluations; }, kNoBody).stopped);
  EXPECT_EQ(evaluations, 0);
}

TEST(RunSession, AResumeRestoresTheCountersAndDropsTheRowsAfterTheCheckpoint) {
  const auto config = session_config("resume");
  std::string run_dir;
  {
    RunSession session(config, RunKind::Pixel);
    session.open(false, kNoRead);
    step_to(session, 12);
    session.checkpoint([](torch::serialize::OutputArchive& archive) { archive.write("body", torch::tensor(7)); });
    step_to(session, 17);  // rows at 15 that the resumed run writes again
    run_dir = session.run_dir();
  }
  EXPECT_EQ(rows_named(run_dir, "updates"), 3);
  RunSession resumed(config, RunKind::Pixel);
  int64_t body = 0;
  resumed.open(true, [&](torch::serialize::InputArchive& archive) {
    torch::Tensor value;
    archive.read("body", value);
    body = value.item<int64_t>();
  });
  EXPECT_EQ(body, 7);
  EXPECT_EQ(resumed.env_steps(), 12);
  EXPECT_EQ(resumed.updates(), 24);
  EXPECT_EQ(resumed.episodes(), 3);
  EXPECT_EQ(rows_named(run_dir, "updates"), 2);  // 5, 10
  EXPECT_FALSE(resumed.checkpoint_due());         // the next boundary is 20
}

TEST(RunSession, ANewRunThatFailsBeforeItsFirstCheckpointLeavesNothing) {
  const auto config = session_config("unstarted");
  std::string run_dir;
  {
    RunSession session(config, RunKind::State);
    session.open(false, kNoRead);
    run_dir = session.run_dir();
    EXPECT_TRUE(fs::exists(fs::path(run_dir) / "metrics.csv"));
  }
  EXPECT_FALSE(fs::exists(run_dir));
}

}  // namespace
}  // namespace qwm
