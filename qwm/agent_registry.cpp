#include "qwm/agent_registry.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <stdexcept>

namespace qwm {

// Each agent's factory, defined in its own file (qwm/<kind>.cpp).
AgentFactory make_rlpd, make_expo, make_idql, make_fql, make_awr, make_dsrl, make_qam, make_qsm, make_tdmpc2, make_ezv2;

const std::vector<AgentEntry>& agent_registry() {
  // One row per agent: kind, checkpoint code, factory, summary, config sections, exports, pixels.
  static const std::vector<AgentEntry> table = {
      {"rlpd", 1, make_rlpd, "RLPD: SAC with a critic ensemble and symmetric sampling", {"critic", "actor"}, true, true},
      {"expo", 2, make_expo, "EXPO: a flow base policy, an edit policy and on-the-fly argmax Q",
       {"critic", "flow", "edit", "expo"}, true, true},
      {"idql", 3, make_idql, "IDQL (flow variant): expectile V, best-of-N acting by Q", {"critic", "flow", "value", "idql"},
       true, false},
      {"fql", 4, make_fql, "FQL: a one-step policy distilled from the flow against Q", {"critic", "flow", "fql"}, true, false},
      {"awr", 5, make_awr, "search with V: TD-expectile V and an advantage-weighted flow policy", {"flow", "value", "awr"},
       true, false},
      {"dsrl", 6, make_dsrl, "DSRL: a SAC actor in the noise space of the flow", {"critic", "flow", "actor", "dsrl"}, true,
       false},
      {"qam", 7, make_qam, "QAM: a flow fine-tuned by adjoint matching towards base exp(beta Q)", {"critic", "flow", "qam"},
       true, false},
      {"qsm", 8, make_qsm, "QSM: the flow's implied score matched to beta grad_a Q", {"critic", "flow", "qsm"}, true, false},
      {"tdmpc2", 9, make_tdmpc2, "TD-MPC2: a latent model learnt on windows, MPPI over it", {"tdmpc2"}, false, false},
      {"ezv2", 10, make_ezv2, "EfficientZero V2: a latent model, the Gumbel search over it", {"ezv2"}, false, false},
  };
  return table;
}

namespace {
std::vector<std::string> every_kind() { return agent_kinds_where(nullptr); }
}  // namespace

std::vector<std::string> agent_kinds_where(bool (*keep)(const AgentEntry&)) {
  std::vector<std::string> kinds;
  for (const auto& entry : agent_registry())
    if (!keep || keep(entry)) kinds.push_back(entry.kind);
  return kinds;
}

const AgentEntry& agent_entry(const std::string& kind) {
  for (const auto& entry : agent_registry())
    if (entry.kind == kind) return entry;
  throw std::invalid_argument(fmt::format("agent = '{}' is not known: use one of {}", kind, fmt::join(every_kind(), ", ")));
}

const AgentEntry& agent_of_checkpoint_code(int64_t code) {
  std::vector<std::string> codes;
  for (const auto& entry : agent_registry()) {
    if (entry.checkpoint_code == code) return entry;
    codes.push_back(fmt::format("{} {}", entry.kind, entry.checkpoint_code));
  }
  throw std::runtime_error(fmt::format("checkpoint holds an agent of code {}, which no agent of this qwm has ({}): "
                                       "it was written by another version",
                                       code, fmt::join(codes, ", ")));
}

}  // namespace qwm
