// Options validation and JSON round trips: every bad field is named in the error.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include "models/checkpoint.h"

namespace qwm::models {
namespace {

template <class F>
void expect_invalid(F call, const std::string& needle) {
  try {
    call();
    FAIL() << "expected std::invalid_argument containing '" << needle << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

TEST(Activation, ParsesNamesAndRejectsUnknownOnes) {
  EXPECT_EQ(parse_activation("relu"), Activation::ReLU);
  EXPECT_EQ(parse_activation("Swish"), Activation::SiLU);
  EXPECT_EQ(parse_activation("silu"), Activation::SiLU);
  EXPECT_EQ(parse_activation("GELU"), Activation::GELU);
  for (Activation a : {Activation::ReLU, Activation::SiLU, Activation::GELU, Activation::Tanh, Activation::Mish})
    EXPECT_EQ(parse_activation(activation_name(a)), a);
  expect_invalid([] { parse_activation("sigmoidish"); }, "unknown activation 'sigmoidish'");
  expect_invalid([] { parse_activation("sigmoidish"); }, "relu, silu, swish, gelu");
  const torch::Tensor x = torch::tensor({-1.0, 2.0});
  EXPECT_TRUE(torch::allclose(apply_activation(x, Activation::ReLU), torch::tensor({0.0, 2.0})));
}

TEST(Options, ValidateNamesTheBadField) {
  expect_invalid([] { MLP(MLPOptions{}); }, "MLPOptions.input_dim");
  MLPOptions mlp;
  mlp.input_dim = 3;
  mlp.hidden_sizes = {8, 0};
  expect_invalid([&] { mlp.validate(); }, "MLPOptions.hidden_sizes[1]");

  CriticEnsembleOptions critic;
  critic.state_dim = 3;
  critic.action_dim = 2;
  critic.ensemble_size = 0;
  expect_invalid([&] { critic.validate(); }, "CriticEnsembleOptions.ensemble_size");

  GaussianActorOptions actor;
  actor.state_dim = 3;
  actor.action_dim = 2;
  actor.log_std_min = 3.0;
  expect_invalid([&] { actor.validate(); }, "GaussianActorOptions.log_std_min");

  FlowPolicyOptions flow;
  flow.state_dim = 3;
  flow.action_dim = 2;
  flow.time_embedding_dim = 7;
  expect_invalid([&] { flow.validate(); }, "FlowPolicyOptions.time_embedding_dim");
  flow.time_embedding_dim = 8;
  flow.sampling_steps = 0;
  expect_invalid([&] { flow.validate(); }, "FlowPolicyOptions.sampling_steps");

  EditPolicyOptions edit;
  edit.state_dim = 3;
  edit.action_dim = 2;
  edit.beta = -0.1;
  expect_invalid([&] { edit.validate(); }, "EditPolicyOptions.beta");

  ValueNetOptions value;
  expect_invalid([&] { value.validate(); }, "ValueNetOptions.state_dim");

  DynamicsModelOptions dynamics;
  dynamics.state_dim = 3;
  dynamics.action_dim = 2;
  dynamics.min_std = 0.0;
  expect_invalid([&] { dynamics.validate(); }, "DynamicsModelOptions.min_std");
}

TEST(Options, PaperDefaults) {
  const CriticEnsembleOptions critic;
  EXPECT_EQ(critic.ensemble_size, 10);
  EXPECT_EQ(critic.hidden_sizes, (std::vector<int64_t>{256, 256, 256}));
  EXPECT_TRUE(critic.layer_norm);
  EXPECT_EQ(critic.activation, Activation::ReLU);
  const FlowPolicyOptions flow;
  EXPECT_EQ(flow.time_embedding_dim, 128);
  EXPECT_EQ(flow.blocks, 3);
  EXPECT_EQ(flow.width, 256);
  EXPECT_EQ(flow.sampling_steps, 10);
  EXPECT_EQ(flow.activation, Activation::SiLU);
  EXPECT_DOUBLE_EQ(EditPolicyOptions{}.beta, 0.05);
  EXPECT_EQ(DynamicsModelOptions{}.hidden_sizes, (std::vector<int64_t>{256, 256, 256}));
}

TEST(Options, JsonRoundTripAndStrictKeys) {
  FlowPolicyOptions flow;
  flow.state_dim = 9;
  flow.action_dim = 7;
  flow.activation = Activation::GELU;
  flow.block_expansion = 4;
  const nlohmann::json json = flow;
  EXPECT_EQ(json.at("activation"), "gelu");
  const FlowPolicyOptions back = json.get<FlowPolicyOptions>();
  EXPECT_EQ(nlohmann::json(back), json);

  DynamicsModelOptions dynamics;
  expect_invalid([] { nlohmann::json{{"state_dim", 3}, {"action_dim", 2}, {"widht", 5}}
                          .get<DynamicsModelOptions>(); },
                 "unknown option 'widht'");
  expect_invalid([] { nlohmann::json{{"state_dim", "three"}, {"action_dim", 2}}
                          .get<DynamicsModelOptions>(); },
                 "DynamicsModelOptions.state_dim");
  expect_invalid([] { nlohmann::json{{"state_dim", 3}, {"action_dim", 2}, {"activation", "foo"}}
                          .get<CriticEnsembleOptions>(); },
                 "CriticEnsembleOptions.activation");
  // Missing keys keep defaults.
  const auto partial = nlohmann::json{{"state_dim", 3}, {"action_dim", 2}}.get<CriticEnsembleOptions>();
  EXPECT_EQ(partial.ensemble_size, 10);
}

}  // namespace
}  // namespace qwm::models
