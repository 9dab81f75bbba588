// Replay: ring buffer order, symmetric sampling proportions, Robomimic HDF5 round trip and errors.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <ATen/CPUGeneratorImpl.h>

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
  torch::serialize::OutputArchive out;
  replay.save(out);
  const std::string path = ::testing::TempDir() + "qwm_replay.pt";
  out.save_to(path);
  torch::serialize::InputArchive in;
  in.load_from(path);
  ReplayBuffer restored(4, 2, 1, 0.5);
  restored.load(in);
  EXPECT_EQ(restored.online().insertions(), 6);
  EXPECT_TRUE(torch::equal(restored.online().contents().rewards, replay.online().contents().rewards));
  EXPECT_TRUE(torch::equal(restored.online().contents().terminals, replay.online().contents().terminals));
  ReplayBuffer other_dims(4, 3, 1, 0.5);
  torch::serialize::InputArchive again;
  again.load_from(path);
  EXPECT_NE(error_of([&] { other_dims.load(again); }).find("state/action dims"), std::string::npos);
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

}  // namespace
}  // namespace qwm
