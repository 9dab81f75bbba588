#pragma once
// The tree of one decision (`qwm diagnose --tree`, docs/search.md "The tree of one decision"): one
// evaluation episode is played as `qwm eval --seed S --episodes 1` plays it, and the decision at
// one of its steps is made with the tree planner's trace on (search/tree_trace.h), which changes no
// decision. Written as tree.json (every node, the chosen root action and path) and tree.png.
#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "qwm/evaluator.h"  // EnvFactory
#include "search/tree_trace.h"

namespace qwm {

class QwmPolicy;

struct TreeDiagnoseOptions {
  uint64_t seed = 1'000'000'007;  // the episode's seed (qwm eval's first episode)
  int step = 0;                   // the decision at this env step of the episode (0: the first)
  std::string checkpoint = "latest";  // which of the run's checkpoints acts (qwm/run_folder.h)
};

struct TreeDiagnosis {
  search::DecisionTree tree;
  std::vector<double> executed_action;  // what the episode executed at that step
  uint64_t seed = 0;
  int step = 0;
};

// The decision at options.step of the episode of options.seed, traced. Needs the tree planner with
// the search active at evaluation; throws std::invalid_argument when the episode ends before the step.
TreeDiagnosis diagnose_tree(QwmPolicy& policy, const EnvFactory& make_env, const std::vector<std::string>& obs_keys,
                            const TreeDiagnoseOptions& options);
// The same on a run folder's checkpoint with the search on at evaluation (search.* overridable).
TreeDiagnosis diagnose_tree_of_run(const std::string& run_dir, const std::vector<std::string>& overrides,
                                   const TreeDiagnoseOptions& options);

nlohmann::json tree_to_json(const TreeDiagnosis& diagnosis);
// DIR/tree.json and DIR/tree.png (nodes by depth, coloured by score, the chosen path thick), atomically.
void write_tree_diagnosis(const TreeDiagnosis& diagnosis, const std::string& dir);

}  // namespace qwm
