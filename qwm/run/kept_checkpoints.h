#pragma once
// train.keep_checkpoints (docs/training.md "Kept checkpoints"): the agents a run keeps at its
// evaluations beside checkpoints/latest.pt. every_eval writes checkpoints/eval-<env_steps>.pt at
// each evaluation; best writes checkpoints/best.pt when an evaluation's success rate is strictly
// above every earlier one's (so the earliest of equal rates stays best). Each holds the run
// header, "meta/eval" ([env_steps, success rate], float64) and the evaluated agent, no replay: they
// are read by qwm eval, export and diagnose (--checkpoint best | eval-N), not resumed from.
//
// A resume goes back to latest.pt, so what was kept after it is undone: eval files past it are
// removed and best.pt returns to the best as of latest.pt. For that, the first new best after a
// checkpoint first copies the best.pt it replaces to best-before.pt, which the next checkpoint drops.
#include <torch/serialize.h>

#include <cstdint>
#include <functional>
#include <optional>
#include <string>

#include "qwm/run_config.h"
#include "qwm/run_folder.h"

namespace qwm {

class KeptCheckpoints {
 public:
  using WriteBody = std::function<void(torch::serialize::OutputArchive&)>;

  KeptCheckpoints(std::string run_dir, RunKind kind, KeepCheckpoints keep);

  // A run resumed from latest.pt at `env_steps`: what was kept after it is undone (see above) and
  // the best so far is read back from best.pt.
  void resume_at(int64_t env_steps);
  // After an evaluation with `success` at counters.env_steps: the files train.keep_checkpoints names,
  // the agent's entries written by `write_agent`. Nothing at all with keep_checkpoints none.
  void keep(const RunCounters& counters, const RunConfig& config, double success, const WriteBody& write_agent);
  // latest.pt was just written: the best as of it is best.pt.
  void checkpointed();
  // The success rate of best.pt (none before the first evaluation, or without best).
  std::optional<double> best_success() const { return best_success_; }

 private:
  std::string run_dir_;
  RunKind kind_;
  KeepCheckpoints keep_;
  std::optional<double> best_success_;
};

// The "meta/eval" entry of a kept checkpoint file: where and how well the agent was evaluated.
struct KeptEvaluation {
  int64_t env_steps = 0;
  double success = 0;
};
// Reads it from `path`; none when the file does not exist. Throws a one-line error for a file that
// is not a kept checkpoint.
std::optional<KeptEvaluation> read_kept_evaluation(const std::string& path);

}  // namespace qwm
