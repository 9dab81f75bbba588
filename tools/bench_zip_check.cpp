// qwm bench zip-check: what models/zip_check.h costs on a run checkpoint of realistic size, next to
// LibTorch's own load of the same file (docs/reliability.md, "Checked archives").
//
// Without --checkpoint it writes one as `qwm train` does (save_run_checkpoint): the agent of
// configs/<agent>/lift.yaml with configs/profiles/cpu.yaml, and a replay buffer of --transitions
// random Lift transitions (200,000: a full run of the cpu profile). Each of --runs rounds times, on
// the file as the page cache holds it after the first read:
//   check     models::check_zip_file (every entry's CRC-32)
//   libtorch  torch::serialize::InputArchive::load_from alone (LibTorch reads every record)
//   resume    load_run_checkpoint with the agent and the replay read, as `qwm train --resume` does
//             (the check included)
#ifdef QWM_BUILD_BENCH
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <functional>
#include <iostream>
#include <string>
#include <vector>

#include "models/zip_check.h"
#include "qwm/agent.h"
#include "qwm/replay.h"
#include "qwm/run_config.h"
#include "qwm/run_folder.h"
#include "tools/command_registry.h"

namespace fs = std::filesystem;

namespace {

constexpr int64_t kLiftStateDim = 19, kLiftActionDim = 7;

struct BenchZipOptions {
  bool json = false;
  int runs = 5;
  int64_t transitions = 200000;
  std::string agent = "rlpd";
  std::string configs = "configs";
  std::string checkpoint;  // an existing run's latest.pt instead of the written one
};

qwm::RunConfig lift_config(const BenchZipOptions& o) {
  const fs::path base = fs::path(o.configs) / o.agent / "lift.yaml", profile = fs::path(o.configs) / "profiles/cpu.yaml";
  if (!fs::exists(base) || !fs::exists(profile))
    throw std::runtime_error(fmt::format("bench zip-check needs {} and {}: run it from the repository root or pass --configs",
                                         base.string(), profile.string()));
  return qwm::load_run_config({base.string(), profile.string()}, {});
}

qwm::ReplayBuffer random_replay(const qwm::RunConfig& config, int64_t transitions) {
  qwm::ReplayBuffer replay(std::max(config.replay.capacity, transitions), kLiftStateDim, kLiftActionDim,
                           config.replay.offline_ratio);
  for (int64_t i = 0; i < transitions; ++i)
    replay.add(torch::randn({kLiftStateDim}), torch::rand({kLiftActionDim}) * 2 - 1, 0.0, torch::randn({kLiftStateDim}),
               i % 400 == 399);
  return replay;
}

double seconds_of(const std::function<void()>& call) {
  const auto start = std::chrono::steady_clock::now();
  call();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

double median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  return values[values.size() / 2];
}

void run_bench_zip_check(const BenchZipOptions& o) {
  const auto config = lift_config(o);
  auto agent = qwm::make_agent(config, kLiftStateDim, kLiftActionDim);
  qwm::ReplayBuffer replay = random_replay(config, o.checkpoint.empty() ? o.transitions : 0);
  const fs::path scratch = fs::temp_directory_path() / fmt::format("qwm-bench-zip-{}", ::getpid());
  const std::string run_dir = (scratch / "run").string();
  if (o.checkpoint.empty()) {
    save_run_checkpoint(run_dir, qwm::RunKind::State, {o.transitions, 0, 0, {}}, config,
                        [&](torch::serialize::OutputArchive& archive) {
                          agent->save(archive);
                          replay.save(archive);
                        });
  } else {
    fs::create_directories(fs::path(run_dir) / "checkpoints");
    fs::copy_file(o.checkpoint, qwm::run_checkpoint_path(run_dir));
  }
  const std::string path = qwm::run_checkpoint_path(run_dir);
  qwm::models::ZipSummary summary;
  std::vector<double> check, libtorch, resume;
  for (int run = 0; run < o.runs; ++run) {
    check.push_back(seconds_of([&] { summary = qwm::models::check_zip_file(path); }));
    libtorch.push_back(seconds_of([&] {
      torch::serialize::InputArchive archive;
      archive.load_from(path);
    }));
    resume.push_back(seconds_of([&] {
      qwm::load_run_checkpoint(run_dir, qwm::RunKind::State, [&](torch::serialize::InputArchive& archive) {
        agent->load(archive);
        replay.load(archive);
      });
    }));
  }
  const double megabytes = static_cast<double>(fs::file_size(path)) / 1e6;
  fs::remove_all(scratch);
  const nlohmann::json result = {{"file_mb", megabytes},       {"entries", summary.entries},
                                 {"runs", o.runs},             {"check_s", check},
                                 {"libtorch_load_s", libtorch}, {"resume_s", resume},
                                 {"check_median_s", median(check)}, {"libtorch_load_median_s", median(libtorch)},
                                 {"resume_median_s", median(resume)}};
  if (o.json) {
    std::cout << result.dump(2) << "\n";
    return;
  }
  std::cout << fmt::format("{:.1f} MB, {} entries, median of {} runs: check {:.1f} ms ({:.0f} MB/s), LibTorch's "
                           "load {:.1f} ms, resume (check included) {:.1f} ms: the check is {:.0f} % of the resume\n",
                           megabytes, summary.entries, o.runs, 1e3 * median(check), megabytes / median(check),
                           1e3 * median(libtorch), 1e3 * median(resume), 100 * median(check) / median(resume));
}

const qwm::cli::Command kBenchZipCheck(
    "bench zip-check", "time models/zip_check on a realistic run checkpoint against LibTorch's load", [](CLI::App& cmd) {
      static BenchZipOptions o;
      cmd.add_flag("--json", o.json, "print JSON");
      cmd.add_option("--runs", o.runs, "timed rounds (the median is reported)")->check(CLI::Range(1, 1000));
      cmd.add_option("--transitions", o.transitions, "replay transitions in the written checkpoint")
          ->check(CLI::Range(int64_t{0}, int64_t{10000000}));
      cmd.add_option("--agent", o.agent, "configs/<agent>/lift.yaml");
      cmd.add_option("--configs", o.configs, "the repository's configs/ folder");
      cmd.add_option("--checkpoint", o.checkpoint, "a state run's latest.pt to time instead (its agent as --agent)");
      cmd.callback([] { run_bench_zip_check(o); });
    });

}  // namespace
#endif  // QWM_BUILD_BENCH
