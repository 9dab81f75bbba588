// `qwm export`: the TorchScript policy written by Agent::export_policy gives the native act(obs,
// Eval) outputs in C++ (torch::jit::load) and in Python (torch.jit.load, Debian's python3-torch),
// for every agent; a QWM run's archive also carries the search's world model and critic.
#include <gtest/gtest.h>
#include <torch/script.h>
#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "error_of.h"
#include "models/checkpoint.h"
#include "models/random.h"
#include "qwm/agent.h"
#include "qwm/agent_registry.h"
#include "qwm/pixel_agent.h"
#include "qwm/qwm_policy.h"
#include "qwm/run_config.h"
#include "qwm/torchscript_export.h"
#include "qwm/trainer.h"
#include "reach_toy_config.h"
#include "search/state.h"

namespace fs = std::filesystem;

namespace qwm {
namespace {

constexpr int64_t kStateDim = 5, kActionDim = 3, kBatch = 6;

RunConfig export_config(const std::string& agent) {
  RunConfig config;
  config.agent = agent;
  config.seed = 3;
  config.critic.ensemble_size = 3;
  config.critic.hidden_sizes = {16, 16};
  config.actor.hidden_sizes = {16, 16};
  config.actor.layer_norm = true;  // both MLP paths: with and without LayerNorm (edit)
  config.flow.width = 16;
  config.flow.blocks = 2;
  config.flow.time_embedding_dim = 8;
  config.flow.sampling_steps = 3;
  config.edit.hidden_sizes = {16};
  config.edit.beta = 0.3;  // large enough that edits, and so the argmax, matter
  config.expo.otf_samples = 4;
  config.idql.samples = 5;
  config.value.hidden_sizes = {16};
  config.fql.policy.hidden_sizes = {16, 16};
  return config;
}

std::string python_with_torch() {
  for (const std::string python : {"/usr/bin/python3", "python3"})
    if (std::system((python + " -c 'import torch' > /dev/null 2>&1").c_str()) == 0) return python;
  return "";
}

// Saves `fixture` (inputs, noise, the native actions) beside the policy and has Python's
// torch.jit.load reproduce them (tests/qwm/check_export.py; `mode` "pixel" for pixel inputs).
void expect_python_matches(const std::string& policy_path, torch::jit::Module& fixture, const fs::path& dir,
                           const std::string& mode) {
  const std::string fixture_path = (dir / "fixture.pt").string();
  fixture.save(fixture_path);
  const std::string python = python_with_torch();
  ASSERT_FALSE(python.empty()) << "no python3 with torch (Debian python3-torch; run tools/setup)";
  const std::string command =
      python + " " + QWM_SOURCE_DIR + "/tests/qwm/check_export.py " + policy_path + " " + fixture_path + " " + mode;
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
}

class Export : public ::testing::TestWithParam<std::string> {};

TEST_P(Export, TorchScriptMatchesNativeInCppAndPython) {
  const std::string kind = GetParam();
  auto config = export_config(kind);
  config.flow.clip_each_step = kind == "qsm";  // both samplers of the flow: clipped at the end or every step
  auto agent = make_agent(config, kStateDim, kActionDim);
  const fs::path dir = fs::temp_directory_path() / ("qwm_export_" + kind);
  fs::create_directories(dir);
  const std::string policy_path = (dir / "policy.pt").string();
  agent->export_policy(policy_path, {kind, "toy", {"state"}, kStateDim, kActionDim});

  torch::manual_seed(11);
  const auto obs = torch::randn({kBatch, kStateDim});
  auto loaded = torch::jit::load(policy_path);
  EXPECT_EQ(loaded.attr("kind").toStringRef(), kind);
  EXPECT_EQ(loaded.attr("action_dim").toInt(), kActionDim);
  EXPECT_EQ(loaded.attr("obs_keys").toListRef().size(), 1u);

  torch::Tensor expected, got, noise = torch::zeros({1});
  if (kind != "rlpd" && kind != "dsrl") {  // those two evaluate deterministically
    // act(Eval) draws its noise from the agent's generator first (EXPO and IDQL: the flow's
    // [B, n, A]; FQL, awr, QSM and QAM: one [B, A]): replay it.
    const int64_t draws = kind == "expo" ? 4 : kind == "idql" ? 5 : 0;
    auto replay = agent->generator().clone();
    expected = agent->act(obs, ActMode::Eval);
    noise = models::standard_normal(draws > 0 ? std::vector<int64_t>{kBatch, draws, kActionDim}
                                              : std::vector<int64_t>{kBatch, kActionDim},
                                    obs.options(), replay);
    got = loaded.run_method("act_from_noise", obs, noise).toTensor();
    const auto sampled = loaded.forward({obs}).toTensor();
    EXPECT_EQ(sampled.sizes(), expected.sizes());
    EXPECT_LE(sampled.abs().max().item<float>(), 1.0f);
  } else {
    expected = agent->act(obs, ActMode::Eval);
    got = loaded.forward({obs}).toTensor();
  }
  ASSERT_EQ(got.sizes(), expected.sizes());
  EXPECT_LT((got - expected).abs().max().item<float>(), 1e-5f);
  // Not a constant policy: different states give different actions.
  EXPECT_GT((expected[0] - expected[1]).abs().max().item<float>(), 1e-3f);

  torch::jit::Module fixture("__torch__.ExportFixture");
  fixture.register_buffer("obs", obs);
  fixture.register_buffer("noise", noise);
  fixture.register_buffer("expected", expected);
  expect_python_matches(policy_path, fixture, dir, "");
}

// Every agent whose registry row says it exports (qwm/agent_registry.cpp).
INSTANTIATE_TEST_SUITE_P(EveryAgent, Export,
                         ::testing::ValuesIn(agent_kinds_where([](const AgentEntry& e) { return e.exports; })));

// From pixels: the encoder (both cameras, proprio, instruction) in front of the inner policy.
class PixelExport : public ::testing::TestWithParam<std::string> {};

TEST_P(PixelExport, TorchScriptMatchesNativeInCppAndPython) {
  const std::string kind = GetParam();
  auto config = export_config(kind);
  config.task = "libero_28";
  config.pixel.image_size = 32;
  config.pixel.conv_channels = 4;
  config.pixel.feature_dim = 8;
  constexpr int64_t kProprio = 15, kActions = 7;
  PixelAgent agent(config, kProprio, kActions);
  const fs::path dir = fs::temp_directory_path() / ("qwm_pixel_export_" + kind);
  fs::create_directories(dir);
  const std::string policy_path = (dir / "policy.pt").string();
  agent.export_policy(policy_path, {kind, "libero_28", config.pixel.cameras, kProprio, kActions});

  torch::manual_seed(5);
  models::PixelObservation obs;
  for (int c = 0; c < 2; ++c)
    obs.images.push_back(torch::randint(0, 256, {kBatch, 32, 32, 3}, torch::TensorOptions().dtype(torch::kUInt8)));
  obs.proprio = torch::randn({kBatch, kProprio});
  obs.tokens = torch::randint(0, 5, {kBatch, 16}, torch::kLong);
  auto loaded = torch::jit::load(policy_path);
  std::vector<torch::jit::IValue> inputs{obs.images[0], obs.images[1], obs.proprio, obs.tokens};
  torch::Tensor expected, got, noise = torch::zeros({1});
  if (kind == "expo") {
    auto replay = agent.generator().clone();
    expected = agent.act(obs, ActMode::Eval);
    noise = models::standard_normal({kBatch, 4, kActions}, obs.proprio.options(), replay);
    auto with_noise = inputs;
    with_noise.push_back(noise);
    got = loaded.get_method("act_from_noise")(with_noise).toTensor();
  } else {
    expected = agent.act(obs, ActMode::Eval);
    got = loaded.forward(inputs).toTensor();
  }
  ASSERT_EQ(got.sizes(), expected.sizes());
  EXPECT_LT((got - expected).abs().max().item<float>(), 1e-5f);
  EXPECT_GT((expected[0] - expected[1]).abs().max().item<float>(), 1e-4f);  // the images matter

  torch::jit::Module fixture("__torch__.PixelExportFixture");
  fixture.register_buffer("agentview_rgb", obs.images[0]);
  fixture.register_buffer("eye_in_hand_rgb", obs.images[1]);
  fixture.register_buffer("proprio", obs.proprio);
  fixture.register_buffer("tokens", obs.tokens);
  fixture.register_buffer("noise", noise);
  fixture.register_buffer("expected", expected);
  expect_python_matches(policy_path, fixture, dir, "pixel");
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(BothAgents, PixelExport,
                         ::testing::ValuesIn(agent_kinds_where([](const AgentEntry& e) { return e.pixels; })));

TEST(ExportErrors, RunWithoutCheckpointOrWithACorruptOneSaysSo) {
  const fs::path dir = fs::temp_directory_path() / "qwm_export_errors";
  fs::remove_all(dir);
  EXPECT_THROW(export_run(dir.string(), (dir / "p.pt").string()), std::runtime_error);
  fs::create_directories(dir / "checkpoints");
  std::ofstream(dir / "config.yaml") << "task: reach1d\nagent: rlpd\n";
  try {
    export_run(dir.string(), (dir / "p.pt").string());
    FAIL() << "a run without a checkpoint exported";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no checkpoint"), std::string::npos) << e.what();
  }
  std::ofstream(dir / "checkpoints" / "latest.pt") << "not a checkpoint";
  try {
    export_run(dir.string(), (dir / "p.pt").string());
    FAIL() << "a corrupt checkpoint exported";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("corrupt"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir / "p.pt"));
}

// A QWM run (world_model.path) exports the search's world model and critic beside the policy
// (docs/training.md "Deploying QWM: the world model and the critic").
struct SearchExportCase {
  std::string agent, critic;  // critic: search.critic
  bool gaussian;              // world model: Gaussian ensemble (its mean head) or deterministic
};

// A frozen world model of the reach toy (state 2, action 1) with non-trivial normalisation.
std::string save_toy_world_model(const fs::path& dir, bool gaussian) {
  models::DynamicsModelOptions options;
  options.state_dim = 2;
  options.action_dim = 1;
  options.hidden_sizes = {16, 16};
  options.layer_norm = gaussian;
  options.gaussian = gaussian;
  options.ensemble_size = gaussian ? 3 : 1;
  models::DynamicsModel model(options);
  torch::manual_seed(5);
  model->set_normalization(torch::randn({2}), torch::rand({2}) + 0.5, torch::randn({1}), torch::rand({1}) + 0.5,
                           torch::randn({2}) * 0.1, torch::rand({2}) + 0.1);
  const std::string path = (dir / "world_model.pt").string();
  models::save_model(model, path);
  return path;
}

// A few env steps of `agent` on the reach toy with export_config's small networks; returns the run folder.
std::string train_toy_run(const std::string& name, const std::string& agent, const std::string& world_model_path,
                          const std::string& search_critic = "mean") {
  auto config = reach_toy_config(name, "qwm_export_runs");
  const auto small = export_config(agent);
  config.agent = agent;
  config.critic = small.critic, config.actor = small.actor, config.flow = small.flow;
  config.edit = small.edit, config.expo = small.expo;
  config.train.env_steps = 30, config.train.start_steps = 20, config.train.batch = 16, config.train.eval_every = 0;
  config.world_model.path = world_model_path;
  config.search.at = SearchAt::None;
  config.search.critic = search::parse_critic_reduction(search_critic);
  return train(config).run_dir;
}

class SearchExport : public ::testing::TestWithParam<SearchExportCase> {};

TEST_P(SearchExport, WorldModelAndCriticMatchTheSearchsModules) {
  const auto& c = GetParam();
  const fs::path dir = fs::temp_directory_path() / ("qwm_search_export_" + c.agent);
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string wm_path = save_toy_world_model(dir, c.gaussian);
  const std::string run_dir = train_toy_run("search_export_" + c.agent, c.agent, wm_path, c.critic);
  const std::string out = (dir / "qwm.pt").string();
  EXPECT_EQ(export_run(run_dir, out), (std::vector<std::string>{"world_model", "critic"}));

  auto loaded = torch::jit::load(out);
  const auto methods = loaded.attr("search_methods").toListRef();
  ASSERT_EQ(methods.size(), 2u);
  EXPECT_EQ(methods[0].toStringRef(), "world_model");
  EXPECT_EQ(methods[1].toStringRef(), "critic");
  torch::manual_seed(13);
  const auto obs = torch::randn({kBatch, 2}), actions = torch::rand({kBatch, 1}) * 2 - 1;
  auto world_model = load_frozen_world_model(wm_path, 2, 1, torch::kCPU);
  const auto next = world_model->predict(obs, actions);
  EXPECT_TRUE(torch::allclose(loaded.run_method("world_model", obs, actions).toTensor(), next, 1e-5, 1e-5));
  EXPECT_GT((next - obs).abs().max().item<float>(), 1e-3f);  // the model moves the state
  auto run = load_run_agent(run_dir);
  const auto q = run.agent->search_critic().q(search::State(obs), actions);
  const auto exported_q = loaded.run_method("critic", obs, actions).toTensor();
  ASSERT_EQ(exported_q.sizes(), q.sizes());
  EXPECT_TRUE(torch::allclose(exported_q, q, 1e-5, 1e-5)) << exported_q << q;
  EXPECT_EQ(loaded.forward({obs}).toTensor().sizes(), actions.sizes());  // the policy is still there

  torch::jit::Module fixture("__torch__.SearchExportFixture");
  for (const auto& [name, value] : {std::pair{"obs", obs}, {"actions", actions}, {"next_obs", next}, {"q", q}})
    fixture.register_buffer(name, value);
  fixture.save((dir / "fixture.pt").string());
  const std::string python = python_with_torch();
  ASSERT_FALSE(python.empty()) << "no python3 with torch (Debian python3-torch; run tools/setup)";
  const std::string command = python + " " + QWM_SOURCE_DIR + "/tests/qwm/check_search_export.py " + out + " " +
                              (dir / "fixture.pt").string();
  EXPECT_EQ(std::system(command.c_str()), 0) << command;
  fs::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Agents, SearchExport,
                         ::testing::Values(SearchExportCase{"rlpd", "mean", false}, SearchExportCase{"expo", "min", true}),
                         [](const auto& info) { return info.param.agent; });

TEST(SearchExport, RunWithoutWorldModelExportsThePolicyAlone) {
  const fs::path dir = fs::temp_directory_path() / "qwm_search_export_none";
  fs::create_directories(dir);
  const std::string out = (dir / "policy.pt").string();
  EXPECT_TRUE(export_run(train_toy_run("search_export_none", "rlpd", ""), out).empty());
  auto loaded = torch::jit::load(out);
  EXPECT_EQ(loaded.attr("search_methods").toListRef().size(), 0u);
  EXPECT_FALSE(loaded.find_method("world_model").has_value());
  EXPECT_FALSE(loaded.find_method("critic").has_value());
  EXPECT_TRUE(loaded.find_method("forward").has_value());
  fs::remove_all(dir);
}

TEST(SearchExport, MissingOrCorruptWorldModelIsOneLineAndWritesNothing) {
  const fs::path dir = fs::temp_directory_path() / "qwm_search_export_bad";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string wm_path = save_toy_world_model(dir, false);
  const std::string run_dir = train_toy_run("search_export_bad", "rlpd", wm_path);
  const std::string out = (dir / "qwm.pt").string();
  fs::remove(wm_path);
  auto error = test_util::error_of<std::runtime_error>([&] { export_run(run_dir, out); });
  EXPECT_NE(error.find("does not exist"), std::string::npos) << error;
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;
  std::ofstream(wm_path) << "not a world model";
  error = test_util::error_of<std::runtime_error>([&] { export_run(run_dir, out); });
  EXPECT_NE(error.find(wm_path), std::string::npos) << error;
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;
  EXPECT_FALSE(fs::exists(out));
  fs::remove_all(dir);
}

TEST(SearchExport, AnUnexportedSearchCriticIsOneLineAndWritesNothing) {
  const fs::path dir = fs::temp_directory_path() / "qwm_search_export_min2";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string run_dir = train_toy_run("search_export_min2", "rlpd", save_toy_world_model(dir, false), "min2");
  const std::string out = (dir / "qwm.pt").string();
  const auto error = test_util::error_of<std::runtime_error>([&] { export_run(run_dir, out); });
  EXPECT_NE(error.find("search.critic = min2 is not exported"), std::string::npos) << error;
  EXPECT_FALSE(fs::exists(out));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace qwm
