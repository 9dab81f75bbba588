#pragma once
// The agent registry: one row per agent (qwm/agent_registry.cpp), from which make_agent, the
// config's `agent` choices (agent_kinds), the checkpoints' agent code, the pixel trainer's choice of
// agents and the test suites over every agent are derived. Adding an agent: docs/training.md
// "Adding an agent or a task".
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "qwm/agent.h"

namespace qwm {

struct RunConfig;

// Builds an agent of one kind (defined in qwm/<kind>.cpp); throws std::invalid_argument on bad options.
using AgentFactory = std::unique_ptr<Agent>(const RunConfig& config, int64_t state_dim, int64_t action_dim);

struct AgentEntry {
  std::string kind;         // the config's `agent`, Agent::kind()
  int64_t checkpoint_code;  // written as agent/kind in every checkpoint: never renumber or reuse one
  AgentFactory* make;
  std::string summary;                        // one line: what it learns and how it acts
  std::vector<std::string> config_sections;   // the RunConfig sections of its own networks and options
  bool exports;  // `qwm export` writes its acting policy as TorchScript (the others plan to act)
  bool pixels;   // the pixel tasks' encoder is wired into its updates (qwm/pixel_agent.h)
};

// Every agent, in the order agent_kinds() and the help list them.
const std::vector<AgentEntry>& agent_registry();
// The row of `kind`; an unknown kind throws std::invalid_argument listing the known ones.
const AgentEntry& agent_entry(const std::string& kind);
// The row a checkpoint's agent code names; a code no row has throws std::runtime_error (one line).
const AgentEntry& agent_of_checkpoint_code(int64_t code);
// The kinds of the rows `keep` accepts, in the registry's order.
std::vector<std::string> agent_kinds_where(bool (*keep)(const AgentEntry&));

}  // namespace qwm
