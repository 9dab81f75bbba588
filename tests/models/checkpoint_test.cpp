// Checkpoint round trips (bitwise equal outputs) and clear errors for every kind of bad file.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>

#include "models/checkpoint.h"

namespace qwm::models {
namespace {

class CheckpointTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::path(QWM_BINARY_DIR) / "test_models_tmp" /
           ::testing::UnitTest::GetInstance()->current_test_info()->name();
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  std::filesystem::path dir_;
};

CriticEnsembleOptions critic_options(int64_t hidden = 16) {
  CriticEnsembleOptions o;
  o.state_dim = 4;
  o.action_dim = 2;
  o.ensemble_size = 3;
  o.hidden_sizes = {hidden, hidden};
  return o;
}

// Expects `call` to throw std::runtime_error whose message contains `needle` and no torch
// backtrace.
template <class F>
void expect_error(F call, const std::string& needle) {
  try {
    call();
    FAIL() << "expected an error containing '" << needle << "'";
  } catch (const std::runtime_error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find(needle), std::string::npos) << message;
    EXPECT_EQ(message.find("Exception raised from"), std::string::npos) << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << "one line: " << message;
  }
}

TEST_F(CheckpointTest, RoundTripsGiveBitwiseEqualOutputs) {
  torch::manual_seed(30);
  const torch::Tensor s = torch::randn({5, 4}), a = torch::rand({5, 2}) * 2 - 1;
  torch::NoGradGuard no_grad;

  CriticEnsemble critic(critic_options());
  save_model(critic, path("critic.qwm"));
  EXPECT_TRUE(torch::equal(load_critic_ensemble(path("critic.qwm"))->forward(s, a),
                           critic->forward(s, a)));

  DynamicsModelOptions d;
  d.state_dim = 4;
  d.action_dim = 2;
  d.hidden_sizes = {8};
  d.ensemble_size = 2;
  d.gaussian = true;
  DynamicsModel dynamics(d);
  dynamics->set_normalization(torch::randn({4}), torch::rand({4}) + 0.5, torch::randn({2}),
                              torch::rand({2}) + 0.5, torch::randn({4}), torch::rand({4}) + 0.5);
  save_model(dynamics, path("dynamics.qwm"));
  DynamicsModel loaded = load_dynamics(path("dynamics.qwm"));
  EXPECT_TRUE(loaded->options().gaussian);
  EXPECT_EQ(loaded->options().ensemble_size, 2);
  EXPECT_TRUE(torch::equal(loaded->delta_std(), dynamics->delta_std()));
  EXPECT_TRUE(torch::equal(loaded->predict_members(s, a), dynamics->predict_members(s, a)));

  FlowPolicyOptions f;
  f.state_dim = 4;
  f.action_dim = 2;
  f.width = 16;
  f.time_embedding_dim = 8;
  FlowPolicy flow(f);
  save_model(flow, path("flow.qwm"));
  const torch::Tensor noise = torch::randn({5, 3, 2});
  EXPECT_TRUE(torch::equal(load_flow_policy(path("flow.qwm"))->sample_from_noise(s, noise),
                           flow->sample_from_noise(s, noise)));

  GaussianActorOptions g;
  g.state_dim = 4;
  g.action_dim = 2;
  g.hidden_sizes = {8};
  GaussianActor actor(g);
  save_model(actor, path("actor.qwm"));
  EXPECT_TRUE(torch::equal(load_gaussian_actor(path("actor.qwm"))->mode(s), actor->mode(s)));

  EditPolicyOptions e;
  e.state_dim = 4;
  e.action_dim = 2;
  e.hidden_sizes = {8};
  e.beta = 0.1;
  EditPolicy edit(e);
  save_model(edit, path("edit.qwm"));
  EditPolicy edit_loaded = load_edit_policy(path("edit.qwm"));
  EXPECT_DOUBLE_EQ(edit_loaded->options().beta, 0.1);
  EXPECT_TRUE(torch::equal(edit_loaded->deterministic_edit(s, a), edit->deterministic_edit(s, a)));

  ValueNetOptions v;
  v.state_dim = 4;
  v.hidden_sizes = {8};
  ValueNet value(v);
  save_model(value, path("value.qwm"));
  EXPECT_TRUE(torch::equal(load_value_net(path("value.qwm"))->forward(s), value->forward(s)));

  const CheckpointHeader header = read_checkpoint_header(path("critic.qwm"));
  EXPECT_EQ(header.kind, "CriticEnsemble");
  EXPECT_EQ(header.options.at("ensemble_size").get<int>(), 3);
  EXPECT_FALSE(header.tensors.empty());
  EXPECT_EQ(header.tensors.front().name, "network.weight_0");
  EXPECT_EQ(header.tensors.front().shape, (std::vector<int64_t>{3, 6, 16}));
  // No temp file is left behind.
  for (const auto& entry : std::filesystem::directory_iterator(dir_))
    EXPECT_EQ(entry.path().string().find(".tmp."), std::string::npos) << entry.path();
}

TEST_F(CheckpointTest, MismatchesAreReportedByName) {
  CriticEnsemble critic(critic_options(16));
  save_model(critic, path("critic.qwm"));
  CriticEnsemble wider(critic_options(32));
  expect_error([&] { load_module(*wider, path("critic.qwm"), "CriticEnsemble"); },
               "'network.weight_0' is [3, 6, 16] in the file, [3, 6, 32] in the module");
  expect_error([&] { load_dynamics(path("critic.qwm")); }, "holds a CriticEnsemble, expected a DynamicsModel");
  expect_error([&] { load_module(*critic, path("critic.qwm"), "FlowPolicy"); }, "expected a FlowPolicy");
  CriticEnsembleOptions no_norm = critic_options(16);
  no_norm.layer_norm = false;
  CriticEnsemble plain(no_norm);
  expect_error([&] { load_module(*plain, path("critic.qwm"), "CriticEnsemble"); },
               "in the file is not in the module");
}

TEST_F(CheckpointTest, MissingTruncatedAndCorruptFilesGiveOneClearError) {
  CriticEnsemble critic(critic_options());
  expect_error([&] { load_critic_ensemble(path("nope.qwm")); }, "does not exist");

  save_model(critic, path("critic.qwm"));
  const auto size = std::filesystem::file_size(path("critic.qwm"));
  std::filesystem::copy_file(path("critic.qwm"), path("truncated.qwm"));
  std::filesystem::resize_file(path("truncated.qwm"), size - 100);
  expect_error([&] { load_critic_ensemble(path("truncated.qwm")); }, "truncated");
  std::filesystem::copy_file(path("critic.qwm"), path("short.qwm"));
  std::filesystem::resize_file(path("short.qwm"), 30);
  expect_error([&] { load_critic_ensemble(path("short.qwm")); }, "truncated");

  // One flipped byte in the tensor data.
  std::filesystem::copy_file(path("critic.qwm"), path("flipped.qwm"));
  {
    std::fstream file(path("flipped.qwm"), std::ios::in | std::ios::out | std::ios::binary);
    file.seekg(static_cast<std::streamoff>(size - 500));
    char byte = 0;
    file.read(&byte, 1);
    file.seekp(static_cast<std::streamoff>(size - 500));
    byte = static_cast<char>(byte ^ 0x5a);
    file.write(&byte, 1);
  }
  expect_error([&] { load_critic_ensemble(path("flipped.qwm")); }, "corrupt");

  {
    std::ofstream junk(path("junk.qwm"), std::ios::binary);
    junk << "this is not a checkpoint\n";
  }
  expect_error([&] { load_critic_ensemble(path("junk.qwm")); }, "not a QWM model checkpoint");
  {
    std::ofstream bad(path("badheader.qwm"), std::ios::binary);
    bad << "QWMMODEL1\n5\n{\"a\":\n";
  }
  expect_error([&] { load_critic_ensemble(path("badheader.qwm")); }, "corrupt header");
}

// A float where an integer goes (found by fuzz_checkpoint: nlohmann's cast of 1e54 to int is
// undefined behaviour) is refused in the header and in the options.
TEST_F(CheckpointTest, AFloatWhereAnIntegerGoesIsRefused) {
  auto write_header = [&](const std::string& name, const std::string& json) {
    std::ofstream out(path(name), std::ios::binary);
    out << "QWMMODEL1\n" << json.size() << "\n" << json << "\n";
  };
  write_header("version.qwm", R"({"format_version": 1.2e54, "kind": "CriticEnsemble", "options": {}, "tensors": [],)"
                              R"( "payload_bytes": 0, "payload_fnv1a64": "0"})");
  expect_error([&] { load_critic_ensemble(path("version.qwm")); }, "format_version: expected an integer, got 1.2e+54");
  CriticEnsembleOptions options;
  EXPECT_THROW(from_json(nlohmann::json{{"ensemble_size", 2.5}}, options), std::invalid_argument);
  EXPECT_THROW(from_json(nlohmann::json{{"hidden_sizes", {8, 1e30}}}, options), std::invalid_argument);
}

}  // namespace
}  // namespace qwm::models
