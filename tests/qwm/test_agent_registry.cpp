// The agent registry (qwm/agent_registry.h) as its spec reads: every registered agent builds from
// the default config and reports its kind; its checkpoint code is the one checkpoints were written
// with before the registry, so old checkpoints load, and a code no agent has is refused in one
// line; the config's choices are the registry's; an unknown agent is a one-line error.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <map>
#include <set>

#include "error_of.h"
#include "qwm/agent.h"
#include "qwm/agent_registry.h"
#include "qwm/config.h"
#include "qwm/pixel_agent.h"
#include "qwm/run_config.h"
#include "qwm/torchscript_export.h"

namespace qwm {
namespace {

constexpr int64_t kStateDim = 3, kActionDim = 2;

RunConfig default_config(const std::string& kind) {
  RunConfig config;
  config.agent = kind;
  return config;
}

TEST(AgentRegistry, EveryAgentBuildsFromTheDefaultConfigAndReportsItsKind) {
  for (const auto& entry : agent_registry()) {
    auto agent = make_agent(default_config(entry.kind), kStateDim, kActionDim);
    ASSERT_NE(agent, nullptr) << entry.kind;
    EXPECT_EQ(agent->kind(), entry.kind);
    const auto actions = agent->act(torch::randn({4, kStateDim}), ActMode::Eval);
    EXPECT_EQ(actions.sizes(), (torch::IntArrayRef{4, kActionDim})) << entry.kind;
  }
}

// The codes checkpoints carry (agent/kind): those of the list before the registry, whose position
// + 1 was the code. A new agent takes a new code; these never change.
TEST(AgentRegistry, CheckpointCodesAreThoseOldCheckpointsCarry) {
  const std::map<std::string, int64_t> written_before{{"rlpd", 1}, {"expo", 2}, {"idql", 3}, {"fql", 4},  {"awr", 5},
                                                      {"dsrl", 6}, {"qam", 7},  {"qsm", 8},  {"tdmpc2", 9}, {"ezv2", 10}};
  std::set<int64_t> codes;
  for (const auto& entry : agent_registry()) {
    EXPECT_TRUE(codes.insert(entry.checkpoint_code).second) << entry.kind << " reuses code " << entry.checkpoint_code;
    if (written_before.count(entry.kind)) EXPECT_EQ(entry.checkpoint_code, written_before.at(entry.kind)) << entry.kind;
    EXPECT_EQ(agent_of_checkpoint_code(entry.checkpoint_code).kind, entry.kind);
  }
  for (const auto& [kind, code] : written_before) EXPECT_EQ(agent_entry(kind).checkpoint_code, code) << kind;
}

// A checkpoint round trip writes the row's code and reads it back into an agent of the same kind;
// another kind's checkpoint, or a code no agent has, is refused in one line.
TEST(AgentRegistry, CheckpointsCarryTheRowsCodeAndAnUnknownCodeIsRefused) {
  for (const auto& entry : agent_registry()) {
    auto agent = make_agent(default_config(entry.kind), kStateDim, kActionDim);
    torch::serialize::OutputArchive out;
    agent->save(out);
    std::stringstream bytes;
    out.save_to(bytes);
    torch::serialize::InputArchive in;
    in.load_from(bytes);
    torch::Tensor code;
    in.read("agent/kind", code);
    EXPECT_EQ(code.item<int64_t>(), entry.checkpoint_code) << entry.kind;
    auto same = make_agent(default_config(entry.kind), kStateDim, kActionDim);
    EXPECT_NO_THROW(same->load(in)) << entry.kind;
  }
  auto rlpd = make_agent(default_config("rlpd"), kStateDim, kActionDim);
  torch::serialize::OutputArchive out;
  rlpd->save(out);
  std::stringstream bytes;
  out.save_to(bytes);
  torch::serialize::InputArchive in;
  in.load_from(bytes);
  auto expo = make_agent(default_config("expo"), kStateDim, kActionDim);
  const auto other_kind = test_util::error_of<std::runtime_error>([&] { expo->load(in); });
  EXPECT_NE(other_kind.find("rlpd"), std::string::npos) << other_kind;
  const auto unknown = test_util::error_of<std::runtime_error>([] { agent_of_checkpoint_code(9999); });
  EXPECT_NE(unknown.find("9999"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("ezv2 10"), std::string::npos) << unknown;
  EXPECT_EQ(unknown.find('\n'), std::string::npos) << unknown;
}

TEST(AgentRegistry, TheConfigsChoicesAreTheRegistrysAndEachSectionExists) {
  std::vector<std::string> kinds;
  for (const auto& entry : agent_registry()) kinds.push_back(entry.kind);
  EXPECT_EQ(agent_kinds(), kinds);
  EXPECT_EQ(agent_kinds_where([](const AgentEntry&) { return true; }), kinds);
  RunConfig defaults;
  std::set<std::string> sections;
  for (const auto& info : config::list_keys(config::describer(defaults)))
    sections.insert(info.key.substr(0, info.key.find('.')));
  for (const auto& entry : agent_registry()) {
    EXPECT_FALSE(entry.summary.empty()) << entry.kind;
    EXPECT_EQ(entry.summary.find('\n'), std::string::npos) << entry.kind;
    for (const auto& section : entry.config_sections)
      EXPECT_TRUE(sections.count(section)) << entry.kind << " reads section '" << section << "', which the config lacks";
  }
  for (const auto& kind : kinds) EXPECT_NO_THROW(load_run_config({}, {"agent=" + kind})) << kind;
}

// An unknown kind: one line naming it and every registered kind, from make_agent and the config.
TEST(AgentRegistry, AnUnknownAgentIsAOneLineErrorListingTheKnownOnes) {
  const auto factory = test_util::error_of<std::invalid_argument>([] { make_agent(default_config("iql"), 3, 2); });
  const auto config = test_util::error_of<config::ConfigError>([] { load_run_config({}, {"agent=iql"}); });
  for (const auto& message : {factory, config}) {
    EXPECT_NE(message.find("iql"), std::string::npos) << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    for (const auto& kind : agent_kinds()) EXPECT_NE(message.find(kind), std::string::npos) << message;
  }
}

// The columns the code reads: an agent that does not export says so when asked to; one not wired
// to pixels is refused by the pixel agent with the list of those that are.
TEST(AgentRegistry, ExportAndPixelColumnsMatchWhatTheAgentsDo) {
  const auto pixel_kinds = agent_kinds_where([](const AgentEntry& e) { return e.pixels; });
  ASSERT_FALSE(pixel_kinds.empty());
  for (const auto& entry : agent_registry()) {
    if (!entry.exports) {
      auto agent = make_agent(default_config(entry.kind), kStateDim, kActionDim);
      const auto message = test_util::error_of<std::runtime_error>(
          [&] { agent->export_policy(::testing::TempDir() + "never.pt", ExportMetadata{entry.kind, "lift", {}, 3, 2}); });
      EXPECT_NE(message.find(entry.kind), std::string::npos) << message;
    }
    if (!entry.pixels) {
      auto config = default_config(entry.kind);
      config.task = "libero_28";
      const auto message = test_util::error_of<std::invalid_argument>([&] { PixelAgent(config, 15, 7); });
      for (const auto& kind : pixel_kinds) EXPECT_NE(message.find(kind), std::string::npos) << message;
    }
  }
}

}  // namespace
}  // namespace qwm
