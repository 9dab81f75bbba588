// Learning from pixels: the pixel agent's critic loss falls on a two-image fixture, only the
// critic's gradient moves the encoder, checkpoints round-trip, and bad inputs are clear errors.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fmt/format.h>
#include <unistd.h>

#include <filesystem>
#include <map>

#include "envs/env.h"
#include "envs/tasks/libero_language.h"
#include "models/checkpoint.h"
#include "qwm/pixel_agent.h"
#include "qwm/pixel_search_policy.h"
#include "qwm/pixel_trainer.h"
#include "qwm/replay.h"

namespace qwm {
namespace {

RunConfig pixel_config(const std::string& agent) {
  RunConfig config;
  config.task = "libero_28";
  config.agent = agent;
  config.seed = 3;
  config.critic.ensemble_size = 2;
  config.critic.hidden_sizes = {32, 32};
  config.actor.hidden_sizes = {32};
  config.flow.width = 32;
  config.flow.blocks = 1;
  config.flow.time_embedding_dim = 8;
  config.flow.sampling_steps = 2;
  config.edit.hidden_sizes = {32};
  config.expo.otf_samples = 2;
  config.train.lr = 1e-3;
  config.train.backup_entropy = false;
  config.pixel.image_size = 32;
  config.pixel.conv_channels = 4;
  config.pixel.feature_dim = 8;
  config.pixel.shift_pad = 2;
  return config;
}

// Two kinds of transitions: from an all-white scene (reward 1, terminal) and an all-black one
// (reward 0): the critic can only tell them apart through the encoder.
PixelBatch fixture(const RunConfig& config, int64_t rows) {
  const int64_t s = config.pixel.image_size;
  PixelBatch b;
  auto white = (torch::arange(rows) % 2).to(torch::kUInt8) * 255;  // [B]
  for (int c = 0; c < 2; ++c) {
    b.obs.images.push_back(white.view({rows, 1, 1, 1}).expand({rows, s, s, 3}).contiguous());
    b.next_obs.images.push_back(torch::zeros({rows, s, s, 3}, torch::kUInt8));
  }
  b.obs.proprio = b.next_obs.proprio = torch::zeros({rows, 15});
  b.obs.tokens = b.next_obs.tokens = torch::ones({rows, 16}, torch::kLong);
  b.actions = torch::zeros({rows, 7});
  b.rewards = white.to(torch::kFloat32) / 255;
  b.terminals = b.rewards.clone();
  return b;
}

TEST(PixelAgent, CriticLossFallsOnTwoImagesAndOnlyTheCriticTrainsTheEncoder) {
  for (const std::string kind : {"rlpd", "expo"}) {
    const auto config = pixel_config(kind);
    PixelAgent agent(config, 15, 7);
    const auto batch = fixture(config, 16);
    const auto first = agent.update_critic(batch).at(0).second;
    double last = first;
    for (int i = 0; i < 60; ++i) last = agent.update_critic(batch).at(0).second;
    EXPECT_LT(last, 0.5 * first) << kind;

    std::vector<torch::Tensor> before;
    for (const auto& p : agent.encoder()->parameters()) before.push_back(p.detach().clone());
    agent.update_policy(batch);
    for (size_t i = 0; i < before.size(); ++i)
      EXPECT_TRUE(torch::equal(before[i], agent.encoder()->parameters()[i])) << kind << ": the actor moved the encoder";
    agent.update_critic(batch);
    bool moved = false;
    for (size_t i = 0; i < before.size(); ++i) moved |= !torch::equal(before[i], agent.encoder()->parameters()[i]);
    EXPECT_TRUE(moved) << kind << ": the critic's gradient did not reach the encoder";
  }
}

TEST(PixelAgent, CheckpointRoundTripActsTheSame) {
  const auto config = pixel_config("rlpd");
  PixelAgent agent(config, 15, 7);
  const auto batch = fixture(config, 8);
  agent.update(batch, 2);
  torch::serialize::OutputArchive out;
  agent.save(out);
  const auto path = (std::filesystem::temp_directory_path() / "qwm_pixel_agent.pt").string();
  out.save_to(path);
  auto other_config = config;
  other_config.seed = 11;
  PixelAgent other(other_config, 15, 7);
  torch::serialize::InputArchive in;
  in.load_from(path);
  other.load(in);
  EXPECT_TRUE(torch::allclose(agent.act(batch.obs, ActMode::Eval), other.act(batch.obs, ActMode::Eval)));
  auto wider = config;
  wider.pixel.feature_dim = 9;
  PixelAgent mismatched(wider, 15, 7);
  torch::serialize::InputArchive again;
  again.load_from(path);
  EXPECT_THROW(mismatched.load(again), std::runtime_error);
  std::filesystem::remove(path);
}

TEST(PixelAgent, BadInputsAreOneLineErrors) {
  auto config = pixel_config("expo");
  config.search.at = SearchAt::Eval;
  PixelAgent agent(config, 15, 7);
  EXPECT_THROW(PixelSearchPolicy(agent, config, 15, 7), std::invalid_argument);  // no video world model
  config.video_world_model.path = "/nonexistent/video_world_model.pt";
  EXPECT_THROW(PixelSearchPolicy(agent, config, 15, 7), std::runtime_error);
  config.search.planner = search::PlannerKind::Mppi;  // MPPI plans on state tasks only
  EXPECT_THROW(PixelSearchPolicy(agent, config, 15, 7), std::invalid_argument);
  config.search.planner = search::PlannerKind::Tree;

  // An observation from the env: a wrong image size and a missing key.
  envs::EnvOptions options;
  options.cameras = {"agentview", "robot0_eye_in_hand"};
  options.image_width = options.image_height = 32;
  const auto obs = envs::make_env("libero_28", options)->reset(0);
  PixelConfig pixel = config.pixel;
  EXPECT_EQ(pixel_observation(obs, pixel).images.at(0).sizes(), (std::vector<int64_t>{1, 32, 32, 3}));
  pixel.image_size = 64;
  try {
    pixel_observation(obs, pixel);
    FAIL() << "an image of the wrong size was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("32 x 32"), std::string::npos) << e.what();
  }
  pixel = config.pixel;
  pixel.proprio_keys = {"ee_pos", "object"};
  EXPECT_THROW(pixel_observation(obs, pixel), std::invalid_argument);

  // A state-task (Robomimic) file given to a pixel task.
  DemoData demos;
  demos.transitions.obs = torch::zeros({2, 3});
  demos.transitions.actions = torch::zeros({2, 7});
  demos.transitions.rewards = torch::zeros({2});
  demos.transitions.next_obs = torch::zeros({2, 3});
  demos.transitions.terminals = torch::zeros({2});
  demos.episode_starts = {0};
  demos.episode_lengths = {2};
  demos.demo_names = {"demo_0"};
  const auto path = (std::filesystem::temp_directory_path() / "qwm_state_demos.hdf5").string();
  save_robomimic_demos(path, demos, "state");
  try {
    load_libero_pixel_demos(path, "libero_28", config.pixel);
    FAIL() << "a robomimic file was accepted for a pixel task";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("robomimic"), std::string::npos) << e.what();
  }
  std::filesystem::remove(path);
}

}  // namespace
}  // namespace qwm

namespace qwm {
namespace {

// Critic losses of a run folder, by env step.
std::map<int64_t, double> critic_losses(const std::string& run_dir) {
  std::map<int64_t, double> out;
  for (const auto& row : read_metrics(run_dir))
    if (row.metric == "critic_loss") out[row.env_steps] = row.value;
  return out;
}

TEST(PixelTrainer, AResumedRunRepeatsTheUninterruptedOne) {
  const auto dir = std::filesystem::temp_directory_path() / fmt::format("qwm_pixel_resume_{}", ::getpid());
  auto config = pixel_config("expo");
  config.runs_dir = dir.string();
  config.train.horizon = 10;
  config.train.env_steps = 40;
  config.train.start_steps = 5;
  config.train.batch = 4;
  config.train.utd = 1;
  config.train.eval_every = 0;
  config.train.eval_episodes = 1;
  config.train.log_every = 5;
  config.train.checkpoint_every = 20;
  config.train.progress = false;
  config.replay.capacity = 200;
  config.pixel.frame_stack = 2;  // the acting history and the replay's stacking both take part
  config.name = "whole";
  train_pixel(config);
  config.name = "cut";
  config.train.env_steps = 20;
  train_pixel(config);
  auto resumed = load_run_config_for_resume((dir / "cut").string(), {"train.env_steps=40"});
  TrainOptions resume;
  resume.resume = true;
  train_pixel(resumed, resume);
  const auto whole = critic_losses((dir / "whole").string()), cut = critic_losses((dir / "cut").string());
  ASSERT_EQ(whole.size(), cut.size());
  for (const auto& [step, loss] : whole) EXPECT_DOUBLE_EQ(cut.at(step), loss) << "env step " << step;
  std::filesystem::remove_all(dir);
}

TEST(PixelSearchPolicy, TheSearchChoosesActionsFromPixelsWithTheVideoWorldModel) {
  auto config = pixel_config("expo");
  models::VideoWorldModelOptions o;
  o.cameras = config.pixel.cameras;
  o.autoencoder.image_size = config.pixel.image_size;
  o.autoencoder.width = 8;
  o.autoencoder.latent_channels = 2;
  o.proprio_dim = 15;
  o.action_dim = 7;
  o.vocab_size = static_cast<int64_t>(envs::tasks::instruction_vocabulary().size()) + 1;
  o.width = 8;
  o.groups = 4;
  o.condition_dim = 16;
  o.action_hidden = 16;
  const auto dir = std::filesystem::temp_directory_path() / fmt::format("qwm_pixel_search_{}", ::getpid());
  std::filesystem::create_directories(dir);
  const auto path = (dir / "video_world_model.pt").string();
  models::save_model(models::VideoWorldModel(o), path);
  config.video_world_model.path = path;
  config.search.at = SearchAt::Both;
  config.search.params.n = 3;
  config.search.params.k = 2;
  config.search.params.depth = 2;
  config.search.params.beam = 2;
  PixelAgent agent(config, 15, 7);
  PixelSearchPolicy policy(agent, config, 15, 7);
  const auto obs = fixture(config, 2).obs;
  for (ActMode mode : {ActMode::Eval, ActMode::Sample}) {
    const auto actions = policy.act(obs, mode);
    ASSERT_EQ(actions.sizes(), (std::vector<int64_t>{2, 7}));
    EXPECT_LE(actions.abs().max().item<double>(), 1.0);
  }
  EXPECT_EQ(policy.search_calls(), 2);

  // A short training run that collects and evaluates with the search.
  config.runs_dir = (dir / "runs").string();
  config.train.horizon = 6;
  config.train.env_steps = 12;  // two whole episodes
  config.train.start_steps = 4;
  config.train.batch = 4;
  config.train.utd = 1;
  config.train.eval_every = 0;
  config.train.eval_episodes = 1;
  config.train.progress = false;
  config.replay.capacity = 50;
  const auto summary = train_pixel(config);
  EXPECT_EQ(summary.env_steps, 12);
  ASSERT_TRUE(summary.last_eval.has_value());

  // A world model of other frames is refused, naming what differs.
  o.autoencoder.image_size = 64;
  models::save_model(models::VideoWorldModel(o), path);
  try {
    PixelSearchPolicy other(agent, config, 15, 7);
    FAIL() << "a 64 px world model was accepted for 32 px frames";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("64 px"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace qwm
