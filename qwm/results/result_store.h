#pragma once
// The results store (docs/results.md, "The results store"): one small JSON file per finished run,
// results/<study>/<task>/<system>/s<seed>.json, committed to the repository so that a result
// outlives the machine it ran on. A record holds what a table needs and what makes it checkable:
// the commit, the resolved config, the data file's checksum, the evaluation curve, the final
// evaluation (per-episode outcomes included, so that two systems' finals pair episode by episode),
// wall time and the machine's load. Records are written atomically, and only for finished runs.
#include <cstdint>
#include <string>
#include <vector>

#include "qwm/evaluator.h"  // EvalResult

namespace qwm::results {

struct CurvePoint {
  int64_t env_steps = 0;
  double success = 0;
  int episodes = 0;
};

struct FinalEvaluation {
  EvalResult result;   // episodes, successes, rate, Wilson interval, per-episode outcomes
  uint64_t seed = 0;   // episode i reset with seed + i
};

struct InputFile {
  std::string path, checksum;  // demos: of the transitions read (qwm/results/sweep.h); a model: file_checksum
};

struct RunResult {
  std::string study, task, system;
  int64_t seed = 0;
  std::string commit;          // the repository's HEAD when the run finished, "+dirty" if the tree was
  std::string config;          // the run's resolved config.yaml
  InputFile data, world_model;  // world_model.path empty: the run used none
  int64_t env_steps = 0;
  std::vector<CurvePoint> curve;
  FinalEvaluation final_eval;
  double wall_seconds = 0;     // training (every resumed segment) and the final evaluation
  double load_mean = 0, load_max = 0;  // /proc/loadavg's 1-minute figure, sampled while it ran
  int slots = 1, threads = 1;  // runs at once, LibTorch threads each
  std::string finished_at;     // UTC, ISO 8601
  std::string host;
};

// <store>/<study>/<task>/<system>/s<seed>.json
std::string result_path(const std::string& store, const std::string& study, const std::string& task,
                        const std::string& system, int64_t seed);

std::string to_json_text(const RunResult& result);
// Throws std::runtime_error naming `source` and the first missing or ill-typed field.
RunResult from_json_text(const std::string& text, const std::string& source);

void write_result(const std::string& path, const RunResult& result);  // atomic (models/atomic_file.h)
RunResult read_result(const std::string& path);                       // throws naming the file
bool has_result(const std::string& path);                             // the file exists and parses

// Every record under <store>/<study>/, in path order; a damaged one throws naming it.
std::vector<RunResult> read_study(const std::string& store, const std::string& study);

// "fnv1a64:<16 hex digits>" of the file's bytes (a fingerprint, not a signature); throws naming a
// file that cannot be read. text_checksum: the same of a string.
std::string file_checksum(const std::string& path);
std::string text_checksum(const std::string& text);

// The evaluation curve of a run folder (its eval_success_rate rows), each point `episodes` long.
std::vector<CurvePoint> read_eval_curve(const std::string& run_dir, int episodes);
// The run's training wall time: the sum of each resumed segment's last wall_seconds row (a
// resumed process counts from 0 again).
double training_wall_seconds(const std::string& run_dir);

}  // namespace qwm::results
