// Replay: ring buffer order, symmetric sampling proportions, windows of consecutive steps, Robomimic
// HDF5 round trip and errors.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <ATen/CPUGeneratorImpl.h>

#include <H5Cpp.h>

#include <set>

#include "envs/dataset/hdf5_dataset.h"
#include "envs/env.h"
#include "envs/experts/expert.h"
#include "qwm/reach_demos.h"
#include "qwm/replay.h"
#include "error_of.h"

namespace qwm {
namespace {

Batch rows_with_reward(int64_t n, float reward, float first_obs = 0) {
  auto obs = torch::arange(n, torch::kFloat32).unsqueeze(1).repeat({1, 2}) + first_obs;
  return {obs, torch::zeros({n, 1}), torch::full({n}, reward), obs + 1, torch::zeros({n})};
}

using qwm::test_util::error_of;

// `replay` saved to a checkpoint file in the test temp dir, and that file's path.
std::string saved(const ReplayBuffer& replay, const std::string& name) {
  torch::serialize::OutputArchive out;
  replay.save(out);
  const std::string path = ::testing::TempDir() + name;
  out.save_to(path);
  return path;
}
// A fresh buffer of `capacity` rows (state 2, action 1, half demos) loaded from `path`.
ReplayBuffer loaded(const std::string& path, int64_t capacity) {
  torch::serialize::InputArchive in;
  in.load_from(path);
  ReplayBuffer replay(capacity, 2, 1, 0.5);
  replay.load(in);
  return replay;
}

TEST(Replay, RingBufferKeepsTheNewestInOrder) {
  TransitionStore store(3, 2, 1);
  for (int i = 0; i < 5; ++i)
    store.add(torch::full({2}, float(i)), torch::zeros({1}), i, torch::full({2}, float(i + 1)), i == 4);
  EXPECT_EQ(store.size(), 3);
  EXPECT_EQ(store.insertions(), 5);
  const auto rows = store.contents();
  EXPECT_TRUE(torch::equal(rows.rewards, torch::tensor({2.f, 3.f, 4.f})));
  EXPECT_TRUE(torch::equal(rows.terminals, torch::tensor({0.f, 0.f, 1.f})));
  EXPECT_TRUE(torch::equal(rows.next_obs.select(1, 0), torch::tensor({3.f, 4.f, 5.f})));
}

TEST(Replay, SymmetricSamplingSplitsEveryMinibatch) {
  ReplayBuffer replay(100, 2, 1, 0.5);
  replay.set_offline(rows_with_reward(50, 1.f));  // demos are marked by reward 1
  for (int i = 0; i < 40; ++i) replay.add(torch::zeros({2}), torch::zeros({1}), 0.0, torch::zeros({2}), false);
  auto generator = at::make_generator<at::CPUGeneratorImpl>(3);
  const auto batch = replay.sample(64, 5, generator);
  ASSERT_EQ(batch.size(), 320);
  const auto per_minibatch = batch.rewards.reshape({5, 64}).sum(1);
  EXPECT_TRUE(torch::equal(per_minibatch, torch::full({5}, 32.f))) << per_minibatch;
  // Each minibatch: first the offline rows, then the online ones.
  EXPECT_EQ(batch.rewards[0].item<float>(), 1.f);
  EXPECT_EQ(batch.rewards[63].item<float>(), 0.f);

  ReplayBuffer quarter(100, 2, 1, 0.25);
  quarter.set_offline(rows_with_reward(50, 1.f));
  quarter.add(torch::zeros({2}), torch::zeros({1}), 0.0, torch::zeros({2}), false);
  EXPECT_EQ(quarter.sample(256, 1, generator).rewards.sum().item<float>(), 64.f);
}

TEST(Replay, OneEmptySideIsFilledByTheOther) {
  auto generator = at::make_generator<at::CPUGeneratorImpl>(1);
  ReplayBuffer only_demos(10, 2, 1, 0.5);
  only_demos.set_offline(rows_with_reward(5, 1.f));
  EXPECT_EQ(only_demos.sample(16, 2, generator).rewards.sum().item<float>(), 32.f);
  ReplayBuffer only_online(10, 2, 1, 0.5);
  only_online.add(torch::zeros({2}), torch::zeros({1}), 0.0, torch::zeros({2}), false);
  EXPECT_EQ(only_online.sample(16, 1, generator).size(), 16);
  ReplayBuffer empty(10, 2, 1, 0.5);
  EXPECT_NE(error_of([&] { empty.sample(4, 1, generator); }).find("empty"), std::string::npos);
}

TEST(Replay, SaveAndLoadRestoreTheOnlineBuffer) {
  ReplayBuffer replay(4, 2, 1, 0.5);
  for (int i = 0; i < 6; ++i)
    replay.add(torch::full({2}, float(i)), torch::full({1}, 0.5f), i, torch::full({2}, float(i)), i % 2 == 0);
  const auto path = saved(replay, "qwm_replay.pt");
  const auto restored = loaded(path, 4);
  EXPECT_EQ(restored.online().insertions(), 6);
  EXPECT_TRUE(torch::equal(restored.online().contents().rewards, replay.online().contents().rewards));
  EXPECT_TRUE(torch::equal(restored.online().contents().terminals, replay.online().contents().terminals));
  ReplayBuffer other_dims(4, 3, 1, 0.5);
  torch::serialize::InputArchive again;
  again.load_from(path);
  EXPECT_NE(error_of([&] { other_dims.load(again); }).find("state/action dims"), std::string::npos);
}

// Windows of consecutive steps (TD-MPC2's sequences): a row's obs is 100 x episode + step here, so
// a window is right when its obs count up by one inside one hundred.
void add_step(TransitionStore& store, int episode, int step, int stream, bool last) {
  const float obs = 100.f * episode + step;
  store.add(torch::full({2}, obs), torch::zeros({1}), 0.0, torch::full({2}, obs + 1), false, {stream, last});
}
std::set<int> window_starts(const TransitionStore& store, int64_t length, at::Generator& generator) {
  const auto rows = store.gather(store.window_rows(400, length, generator)).obs.select(1, 0).reshape({length, 400});
  std::set<int> starts;
  for (int64_t b = 0; b < 400; ++b) {
    for (int64_t t = 1; t < length; ++t) EXPECT_EQ(rows[t][b].item<float>(), rows[0][b].item<float>() + t);
    starts.insert(static_cast<int>(rows[0][b].item<float>()));
  }
  return starts;
}

TEST(Replay, WindowsFollowOneEpisodeThroughInterleavedEnvs) {
  auto generator = at::make_generator<at::CPUGeneratorImpl>(5);
  TransitionStore store(10, 2, 1);
  // Two envs take turns: episode 1 (4 steps) on stream 0, episode 2 (5 steps) on stream 1.
  for (int step = 0; step < 5; ++step) {
    if (step < 4) add_step(store, 1, step, 0, step == 3);
    add_step(store, 2, step, 1, step == 4);
  }
  EXPECT_EQ(window_starts(store, 3, generator), (std::set<int>{100, 101, 200, 201, 202}));
  // Episode 3 (6 steps) on stream 0 overwrites the 5 oldest rows (100, 200, 101, 201, 102).
  for (int step = 0; step < 6; ++step) add_step(store, 3, step, 0, step == 5);
  EXPECT_EQ(window_starts(store, 3, generator), (std::set<int>{202, 300, 301, 302, 303}));
  EXPECT_NE(error_of([&] { store.window_rows(4, 7, generator); }).find("too few"), std::string::npos);
  // An episode that ends without a stored row (an unstable step) is not joined to the next one.
  TransitionStore cut(4, 2, 1);
  add_step(cut, 4, 0, 0, false);
  cut.end_episode(0);
  add_step(cut, 5, 0, 0, false);
  EXPECT_NE(error_of([&] { cut.window_rows(1, 2, generator); }).find("too few"), std::string::npos);
}

TEST(Replay, DemoAndOnlineWindowsAreTimeMajorAndSurviveACheckpoint) {
  auto generator = at::make_generator<at::CPUGeneratorImpl>(6);
  ReplayBuffer replay(8, 2, 1, 0.5);
  replay.set_offline(rows_with_reward(10, 1.f), {4, 6});  // demos of rows 0-3 and 4-9
  EXPECT_EQ(window_starts(replay.offline(), 4, generator), (std::set<int>{0, 4, 5, 6}));
  for (int step = 0; step < 6; ++step) replay.add(torch::full({2}, 100.f + step), torch::zeros({1}), 0.0,
                                                  torch::full({2}, 101.f + step), false, {0, step == 5});
  const auto batch = replay.sample_windows(8, 3, generator);
  ASSERT_EQ(batch.size(), 24);
  const auto obs = batch.obs.select(1, 0).reshape({3, 8});
  EXPECT_TRUE(torch::equal(obs[1], obs[0] + 1) && torch::equal(obs[2], obs[0] + 2));  // row t * 8 + b: step t
  EXPECT_TRUE(obs[0].narrow(0, 0, 4).lt(10).all().item<bool>());   // each step: the demo rows first
  EXPECT_TRUE(obs[0].narrow(0, 4, 4).ge(100).all().item<bool>());  // then the online ones

  const auto restored = loaded(saved(replay, "qwm_replay_windows.pt"), 8);
  EXPECT_EQ(window_starts(restored.online(), 3, generator), (std::set<int>{100, 101, 102, 103}));
}

// EfficientZero's windows: any stored step starts one, and past its episode's end a window repeats
// the last row with valid false. Demos 0-3 and 4-9, windows of 3: a window at row 3 is [3, 3, 3] with
// valid [1, 0, 0], one at row 8 is [8, 9, 9] with [1, 1, 0]; every row starts some window.
TEST(Replay, PaddedWindowsStartAnywhereAndMarkThePaddingPastTheEnd) {
  auto generator = at::make_generator<at::CPUGeneratorImpl>(7);
  ReplayBuffer replay(8, 2, 1, 1.0);
  replay.set_offline(rows_with_reward(10, 1.f), {4, 6});
  const auto batch = replay.sample_padded_windows(400, 3, generator);
  ASSERT_EQ(batch.size(), 1200);
  ASSERT_TRUE(batch.valid.defined());
  const auto obs = batch.obs.select(1, 0).reshape({3, 400});
  const auto valid = batch.valid.reshape({3, 400});
  std::set<int> starts;
  for (int64_t b = 0; b < 400; ++b) {
    const int start = static_cast<int>(obs[0][b].item<float>());
    const int last = start < 4 ? 3 : 9;  // the start's demo ends there
    starts.insert(start);
    for (int64_t t = 0; t < 3; ++t) {
      EXPECT_EQ(obs[t][b].item<float>(), static_cast<float>(std::min<int>(start + static_cast<int>(t), last))) << b;
      EXPECT_EQ(valid[t][b].item<bool>(), start + t <= last) << b;
    }
  }
  EXPECT_EQ(starts, (std::set<int>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9}));
  // Slices and concatenations keep the marks; plain windows have none.
  EXPECT_TRUE(torch::equal(Batch::cat({batch.slice(0, 5), batch.slice(5, 5)}).valid, batch.valid.narrow(0, 0, 10)));
  EXPECT_FALSE(replay.sample_windows(4, 3, generator).valid.defined());
  EXPECT_THROW(Batch::cat({batch.slice(0, 2), replay.sample_windows(1, 2, generator)}), std::invalid_argument);
}

TEST(Replay, RobomimicFileRoundTripWithFilterKey) {
  const auto demos = reach_expert_demos(4, 11);
  const std::string path = ::testing::TempDir() + "qwm_demos.hdf5";
  save_robomimic_demos(path, demos, "state", {{"train", {"demo_0", "demo_2"}}, {"valid", {"demo_3"}}});
  const auto all = load_robomimic_demos(path, "", {"state"});
  EXPECT_EQ(all.episode_starts.size(), 4u);
  EXPECT_TRUE(torch::allclose(all.transitions.obs, demos.transitions.obs));
  EXPECT_TRUE(torch::equal(all.transitions.terminals, demos.transitions.terminals));
  const auto train = load_robomimic_demos(path, "train", {"state"});
  ASSERT_EQ(train.demo_names, (std::vector<std::string>{"demo_0", "demo_2"}));
  EXPECT_EQ(train.transitions.size(), demos.episode_lengths[0] + demos.episode_lengths[2]);
  // Every expert demo ends in success: exactly one terminal per demo, on its last row.
  EXPECT_EQ(train.transitions.terminals.sum().item<float>(), 2.f);

  EXPECT_NE(error_of([&] { load_robomimic_demos(path, "test", {"state"}); }).find("its filter keys are: train, valid"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_robomimic_demos(path, "", {"object"}); }).find("no key 'obs/object'"),
            std::string::npos);
  EXPECT_NE(error_of([&] { load_robomimic_demos("/nonexistent/x.hdf5", "", {"state"}); }).find("/nonexistent/x.hdf5"),
            std::string::npos);
}

// Robomimic's --exclude-next-obs files and raw robosuite demos lack next_obs, rewards or dones: a
// demo's next_obs is then its next step's obs (the last step's its own), and its reward and done
// are 1 at its last step, 0 before.
TEST(Replay, AFileWithoutNextObsRewardsOrDonesTrainsOnDerivedOnes) {
  const auto demos = reach_expert_demos(2, 5);
  const std::string path = ::testing::TempDir() + "qwm_demos_stripped.hdf5";
  save_robomimic_demos(path, demos, "state", {});
  {
    H5::H5File file(path, H5F_ACC_RDWR);
    for (const std::string demo : {"demo_0", "demo_1"})
      for (const std::string part : {"next_obs", "rewards", "dones"}) file.openGroup("data/" + demo).unlink(part);
  }
  const auto loaded = load_robomimic_demos(path, "", {"state"});
  ASSERT_EQ(loaded.episode_lengths, demos.episode_lengths);
  const auto& t = loaded.transitions;
  EXPECT_TRUE(torch::equal(t.obs, demos.transitions.obs));
  for (size_t k = 0; k < 2; ++k) {
    const int64_t start = loaded.episode_starts[k], n = loaded.episode_lengths[k];
    EXPECT_TRUE(torch::equal(t.next_obs.narrow(0, start, n - 1), t.obs.narrow(0, start + 1, n - 1))) << "demo " << k;
    EXPECT_TRUE(torch::equal(t.next_obs[start + n - 1], t.obs[start + n - 1]));
    auto last = torch::zeros({n});
    last[n - 1] = 1;
    EXPECT_TRUE(torch::equal(t.rewards.narrow(0, start, n), last));
    EXPECT_TRUE(torch::equal(t.terminals.narrow(0, start, n), last));
  }
}

// train.dense_reward: a Lift demo recorded under the sparse reward gets, from its states, exactly
// the rewards a dense-reward env pays along the same actions, and no terminal.
TEST(Replay, DenseRelabelOfALiftDemoIsWhatADenseEnvPaysAlongItsActions) {
  auto sparse = envs::make_env("lift");
  auto expert = envs::make_expert("lift", "ph", 3);
  envs::dataset::Demo demo;
  std::vector<double> states, actions;
  envs::Observation obs = sparse->reset(3);
  demo.model_file = sparse->model_xml();
  for (;;) {
    const auto state = sparse->get_state();
    const auto action = expert->act(obs, *sparse);
    const auto step = sparse->step(action);
    states.insert(states.end(), state.begin(), state.end());
    actions.insert(actions.end(), action.begin(), action.end());
    demo.rewards.push_back(step.reward);
    demo.dones.push_back(step.terminated || step.truncated);
    obs = step.obs;
    if (step.terminated || step.truncated) break;
  }
  ASSERT_EQ(demo.rewards.back(), 1.0);  // the demo succeeded
  const std::size_t steps = demo.rewards.size();
  demo.states = envs::dataset::Array::float64({steps, states.size() / steps}, states);
  demo.actions = envs::dataset::Array::float64({steps, 7}, actions);
  demo.obs["state"] = demo.next_obs["state"] = envs::dataset::Array::float64({steps, 1}, std::vector<double>(steps, 0.0));
  const std::string path = ::testing::TempDir() + "qwm_dense_lift.hdf5";
  {
    envs::dataset::DatasetWriter writer(path, "{}");
    writer.write_demo(demo);
    writer.commit();
  }
  envs::EnvOptions dense_options;
  dense_options.dense_reward = true;
  auto dense = envs::make_env("lift", dense_options);
  dense->reset(3);
  std::vector<float> paid;
  for (std::size_t t = 0; t < steps; ++t)
    paid.push_back(static_cast<float>(dense->step({actions.begin() + 7 * t, actions.begin() + 7 * (t + 1)}).reward));

  auto demos = load_robomimic_demos(path, "", {"state"});
  relabel_dense_rewards(demos, path, "lift");
  EXPECT_TRUE(torch::allclose(demos.transitions.rewards, torch::tensor(paid), 0, 1e-6));
  EXPECT_EQ(demos.transitions.terminals.sum().item<float>(), 0.f);
  EXPECT_GT(demos.transitions.rewards.slice(0, 0, -1).max().item<float>(), 0.25f / 2.25f);  // it grasped first

  // A file without the demos' scenes cannot be relabelled.
  const std::string toy = ::testing::TempDir() + "qwm_dense_toy.hdf5";
  save_robomimic_demos(toy, reach_expert_demos(1, 2), "state");
  auto toy_demos = load_robomimic_demos(toy, "", {"state"});
  EXPECT_NE(error_of([&] { relabel_dense_rewards(toy_demos, toy, "lift"); }).find("no model_file"), std::string::npos);
}

}  // namespace
}  // namespace qwm
