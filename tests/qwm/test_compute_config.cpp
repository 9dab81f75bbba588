// compute.dtype (docs/performance.md, "bfloat16 critic update"): float32 by default, bfloat16 on
// request, refused off the CPU, and handed to the agents' critic ensemble and its target.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "error_of.h"
#include "qwm/agent.h"
#include "qwm/agent_base.h"
#include "qwm/run_config.h"

namespace qwm {
namespace {

TEST(ComputeConfig, Float32ByDefaultBfloat16OnRequest) {
  EXPECT_EQ(load_run_config({}, {}).compute.dtype, torch::kFloat32);
  EXPECT_EQ(load_run_config({}, {"compute.dtype=bfloat16"}).compute.dtype, torch::kBFloat16);
  EXPECT_EQ(load_run_config({}, {"compute.dtype=float32"}).compute.dtype, torch::kFloat32);
  const std::string bad = test_util::error_of<config::ConfigError>([] { load_run_config({}, {"compute.dtype=half"}); });
  EXPECT_NE(bad.find("float32 or bfloat16"), std::string::npos) << bad;
}

TEST(ComputeConfig, Bfloat16IsRefusedOffTheCpu) {
  const std::string message = test_util::error_of<config::ConfigError>(
      [] { load_run_config({}, {"compute.dtype=bfloat16", "device=cuda"}); });
  EXPECT_NE(message.find("compute.dtype = bfloat16"), std::string::npos) << message;
}

TEST(ComputeConfig, ReachesTheAgentsCriticAndItsTarget) {
  for (const char* dtype : {"float32", "bfloat16"}) {
    RunConfig config = load_run_config({}, {std::string("compute.dtype=") + dtype, "critic.ensemble_size=3",
                                            "critic.hidden_sizes=[16,16]", "actor.hidden_sizes=[16,16]"});
    auto agent = make_agent(config, 3, 2);
    auto& base = dynamic_cast<detail::AgentBase&>(*agent);
    EXPECT_EQ(base.critic_network()->network()->compute_dtype(), config.compute.dtype) << dtype;
    EXPECT_EQ(base.target_critic_network()->network()->compute_dtype(), config.compute.dtype) << dtype;
    for (const auto& p : base.critic_network()->parameters()) EXPECT_EQ(p.scalar_type(), torch::kFloat32);
  }
}

}  // namespace
}  // namespace qwm
