#pragma once
// `qwm report` (docs/results.md, "Reports"): a plan's tables and figures from the results store
// alone. Per task and system: the final evaluation's mean +- std over seeds, each seed's rate with
// its Wilson interval, the AUC of the evaluation curve (mean success over training), wall time,
// and the commits the seeds ran on; per plan pair A B: the per-seed differences, their mean with
// a t interval over seeds, and the episode-paired difference of the finals (the same episode
// seeds) with Newcombe's interval. Records that do not match the plan (another budget, another
// final length) are left out and said; a task whose records disagree on the demos' checksum, or
// a row whose seeds ran on different commits, is flagged.
#include <string>
#include <vector>

#include "qwm/results/result_store.h"
#include "qwm/results/sweep_plan.h"

namespace qwm::results {

struct ReportOptions {
  std::string plan_path;          // named in the report's header
  std::string figures_dir;        // non-empty: one PNG per task, <figures_dir>/<plan file stem>-<task>.png
  std::string figures_link;       // how the markdown links the figures (default: figures_dir)
};

// The report as markdown; writes the figures when asked.
std::string report_markdown(const SweepPlan& plan, const std::vector<RunResult>& results, const ReportOptions& options);

// Two-sided 95 % quantile of Student's t with `df` degrees of freedom (df >= 1).
double t_quantile_975(int df);

}  // namespace qwm::results
