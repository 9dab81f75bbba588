// compute.dtype reaches the search's world model (docs/performance.md, "bfloat16 world model in
// the search"): the frozen DynamicsModel that make_policy loads from world_model.path multiplies
// in the config's dtype; float32 by default.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/checkpoint.h"
#include "qwm/agent.h"
#include "qwm/qwm_policy.h"
#include "qwm/run_config.h"
#include "search/adapters.h"

namespace qwm {
namespace {

TEST(WorldModelCompute, TheSearchsWorldModelTakesComputeDtype) {
  models::DynamicsModelOptions options;
  options.state_dim = 3, options.action_dim = 2, options.hidden_sizes = {16, 16};
  const std::string path = ::testing::TempDir() + "qwm_wm_compute_test.pt";
  models::save_model(models::DynamicsModel(options), path);
  for (const char* dtype : {"float32", "bfloat16"}) {
    RunConfig config = load_run_config({}, {std::string("compute.dtype=") + dtype, "world_model.path=" + path,
                                            "critic.ensemble_size=3", "critic.hidden_sizes=[16,16]",
                                            "actor.hidden_sizes=[16,16]"});
    auto agent = make_agent(config, 3, 2);
    auto policy = make_policy(config, *agent, 3, 2);
    auto& world = dynamic_cast<search::DynamicsWorldModel&>(policy->world_model());
    EXPECT_EQ(world.model()->compute_dtype(), config.compute.dtype) << dtype;
    for (const auto& p : world.model()->parameters()) EXPECT_EQ(p.scalar_type(), torch::kFloat32);
  }
  EXPECT_EQ(load_frozen_world_model(path, 3, 2, torch::kCPU)->compute_dtype(), torch::kFloat32);
}

}  // namespace
}  // namespace qwm
