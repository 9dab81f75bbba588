// compute.dtype (docs/performance.md, "bfloat16 critic update"): float32 by default, bfloat16 on
// request, refused off the CPU, and handed to the agents' critic ensemble and its target; with
// compute.channels_last, to the pixel networks (docs/performance.md, "Pixel networks:
// channels-last and bfloat16").
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "error_of.h"
#include "qwm/agent.h"
#include "qwm/agent_base.h"
#include "qwm/pixel_agent.h"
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

TEST(ComputeConfig, ChannelsLastByDefaultContiguousOnRequest) {
  EXPECT_TRUE(load_run_config({}, {}).compute.channels_last);
  EXPECT_FALSE(load_run_config({}, {"compute.channels_last=false"}).compute.channels_last);
  // Channels-last is a layout, not a precision: any device takes it.
  EXPECT_NO_THROW(load_run_config({}, {"compute.channels_last=true", "device=cuda"}));
}

// The pixel encoder of a PixelAgent and the video world model train-vwm builds (its options come
// from video_world_model.model) compute as the config says; the parameters stay float32.
TEST(ComputeConfig, ReachesThePixelNetworks) {
  for (const char* dtype : {"float32", "bfloat16"})
    for (const char* layout : {"true", "false"}) {
      RunConfig config = load_run_config(
          {}, {"task=libero_28", "agent=rlpd", std::string("compute.dtype=") + dtype,
               std::string("compute.channels_last=") + layout, "pixel.image_size=32", "pixel.conv_channels=4",
               "pixel.feature_dim=8", "critic.ensemble_size=2", "critic.hidden_sizes=[16,16]",
               "actor.hidden_sizes=[16]"});
      const auto expected = config.compute.conv();
      PixelAgent agent(config, 15, 7);
      for (size_t k = 0; k < agent.encoder()->options().cameras.size(); ++k) {
        EXPECT_EQ(agent.encoder()->camera(k)->compute().dtype, expected.dtype) << dtype;
        EXPECT_EQ(agent.encoder()->camera(k)->compute().channels_last, expected.channels_last) << layout;
      }
      for (const auto& p : agent.encoder()->parameters()) EXPECT_EQ(p.scalar_type(), torch::kFloat32);
      const auto& model = config.video_world_model.training.model;
      EXPECT_EQ(model.compute.dtype, expected.dtype);
      EXPECT_EQ(model.compute.channels_last, expected.channels_last);
    }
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

// An agent's critic updates in bf16 follow its float32 twin's (same seed, same batch): the loss
// after 30 updates within 2 %, for the two learners the paper's cpu profile runs (RLPD and EXPO).
TEST(ComputeConfig, AgentCriticUpdatesInBfloat16TrackFloat32) {
  torch::manual_seed(0);
  auto obs = torch::randn({64, 3});
  const Batch batch{obs, torch::tanh(obs.narrow(1, 0, 2)), (obs.select(1, 2) > 0).to(torch::kFloat32),
                    torch::randn({64, 3}), torch::zeros({64})};
  for (const char* kind : {"rlpd", "expo"}) {
    double loss[2] = {0, 0};
    for (int bf16 = 0; bf16 < 2; ++bf16) {
      RunConfig config = load_run_config(
          {}, {std::string("agent=") + kind, std::string("compute.dtype=") + (bf16 ? "bfloat16" : "float32"),
               "critic.ensemble_size=4", "critic.hidden_sizes=[64,64]", "actor.hidden_sizes=[32,32]",
               "flow.width=32", "flow.blocks=1", "flow.time_embedding_dim=8", "edit.hidden_sizes=[32,32]",
               "train.lr=0.001", "train.backup_entropy=false"});
      auto agent = make_agent(config, 3, 2);
      for (int i = 0; i < 30; ++i) loss[bf16] = agent->update_critic(batch)[0].second;
    }
    EXPECT_NEAR(loss[1], loss[0], 0.02 * loss[0]) << kind << ": float32 " << loss[0] << ", bfloat16 " << loss[1];
  }
}

}  // namespace
}  // namespace qwm
