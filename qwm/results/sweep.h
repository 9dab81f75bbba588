#pragma once
// `qwm sweep` (docs/results.md, "Sweeps"): runs the cells of a plan that the results store does not
// hold yet, each as child processes of this program (`qwm train`, or `train --resume` for a cell
// with a checkpoint, then `qwm eval` for the final evaluation), `slots` at a time, and writes a
// record into the store when a cell finishes. What a cell reads (the demos, and for the systems
// that search a world model per task and world-model config) is made where missing, as a child in
// a slot of its own, while cells that do not wait for it run.
//
// With a deadline, a cell starts only when its expected time (from the store's finished runs of
// the same task and system, else the plan's minutes) fits before it; at the deadline the running
// trainings get SIGTERM, checkpoint at their next episode end and stop, so the next sweep (on
// this machine or, with the run folders copied, another) resumes them. A SIGTERM or SIGINT to
// the sweep itself does the same at once.
#include <string>

namespace qwm::results {

struct SweepOptions {
  std::string plan_path;
  std::string store = "results";  // the results store
  std::string runs_root = "runs";  // run folders go to <runs_root>/<study>/
  int slots = 1;                   // cells at once
  int threads = 1;                 // LibTorch threads of each
  double stop_after_seconds = 0;   // > 0: the deadline, counted from the start
  double grace_seconds = 300;      // after SIGTERM, SIGKILL whatever still runs
  bool dry_run = false;            // print the cells' state and stop
  std::string program = "/proc/self/exe";  // the qwm program the cells run
};

struct SweepSummary {
  int cells = 0, done_before = 0, finished = 0, failed = 0, left = 0;
};

// Prints each cell's state, what it starts and finishes, and at the end what is left.
SweepSummary run_sweep(const SweepOptions& options);

}  // namespace qwm::results
