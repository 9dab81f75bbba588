// Pixel replay: one stored frame per step (the next observation is the next row), T + 1 rows per
// episode, wrap-around that never links two episodes, 50/50 demo/online sampling, sizes.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <ATen/CPUGeneratorImpl.h>

#include <random>

#include "models/pixel_encoder.h"
#include "qwm/pixel_replay.h"
#include "error_of.h"

namespace qwm {
namespace {

// Frames encode (episode, step): every pixel of camera k holds frame_value(episode, step, k), proprio
// is [episode, step], the action leaving step t is 100 episode + t.
constexpr int64_t kSize = 6;

PixelReplaySpec small_spec() {
  PixelReplaySpec spec;
  spec.cameras = {"agentview_rgb", "eye_in_hand_rgb"};
  spec.image_size = kSize;
  spec.proprio_dim = 2;
  spec.action_dim = 1;
  spec.max_tokens = 3;
  return spec;
}

int64_t frame_value(int64_t episode, int64_t step, int64_t camera) { return (episode * 37 + step * 5 + camera * 101) % 256; }

models::PixelObservation frame(int64_t episode, int64_t step) {
  models::PixelObservation obs;
  for (int64_t k = 0; k < 2; ++k)
    obs.images.push_back(torch::full({kSize, kSize, 3}, frame_value(episode, step, k), torch::kUInt8));
  obs.proprio = torch::tensor({float(episode), float(step)});
  obs.tokens = torch::tensor({episode % 50 + 1, int64_t{7}}, torch::kLong);
  return obs;
}

torch::Tensor action_of(int64_t episode, int64_t step) { return torch::full({1}, float(100 * episode + step)); }

// A demo of `steps` transitions with steps + 1 frames (final = true) or steps frames (final = false).
PixelDemo make_demo(int64_t episode, int64_t steps, bool final, float reward = 0.f) {
  PixelDemo demo;
  const int64_t frames = final ? steps + 1 : steps;
  for (int64_t k = 0; k < 2; ++k) {
    std::vector<torch::Tensor> images;
    for (int64_t t = 0; t < frames; ++t) images.push_back(torch::full({kSize, kSize, 3}, frame_value(episode, t, k), torch::kUInt8));
    demo.images.push_back(torch::stack(images));
  }
  demo.proprio = torch::stack({torch::full({frames}, float(episode)), torch::arange(frames, torch::kFloat32)}, 1);
  demo.actions = (torch::arange(steps, torch::kFloat32) + 100 * episode).unsqueeze(1);
  demo.rewards = torch::full({steps}, reward);
  demo.dones = torch::zeros({steps});
  demo.dones[steps - 1] = 1;
  demo.tokens = torch::tensor({episode % 50 + 1, int64_t{7}}, torch::kLong);
  demo.name = "demo_" + std::to_string(episode);
  return demo;
}

void add_online_episode(PixelTransitionStore& store, int64_t stream, int64_t episode, int64_t steps) {
  store.begin_episode(stream, frame(episode, 0));
  for (int64_t t = 0; t < steps; ++t)
    store.add_step(stream, action_of(episode, t), 0.0, t + 1 == steps, frame(episode, t + 1));
}

// Every stored transition links step t of an episode to step t + 1 of the same episode.
void expect_consistent(const PixelTransitionStore& store, const std::string& when) {
  const auto rows = store.transition_rows();
  if (rows.numel() == 0) return;
  const PixelBatch b = store.gather(rows);
  const auto episode = b.obs.proprio.select(1, 0), step = b.obs.proprio.select(1, 1);
  ASSERT_TRUE(torch::equal(b.next_obs.proprio.select(1, 0), episode)) << when << ": a transition crosses episodes";
  // The next step is t + 1, or t itself for the repeated last frame of a demo without a final
  // next observation (a terminal step).
  const auto next_step = b.next_obs.proprio.select(1, 1);
  ASSERT_TRUE((next_step.eq(step + 1) | (b.terminals.eq(1) & next_step.eq(step))).all().item<bool>()) << when;
  ASSERT_TRUE(torch::equal(b.actions.select(1, 0), episode * 100 + step)) << when;
  const auto e = episode.to(torch::kLong), n = next_step.to(torch::kLong);
  for (int64_t k = 0; k < 2; ++k) {
    const auto expected = (e * 37 + n * 5 + k * 101).remainder(256).to(torch::kUInt8);
    ASSERT_TRUE(torch::equal(b.next_obs.images[k].select(3, 0).select(2, 0).select(1, 0), expected)) << when;
    ASSERT_TRUE(torch::equal(b.next_obs.images[k].amax({1, 2, 3}), b.next_obs.images[k].amin({1, 2, 3}))) << when;
  }
  ASSERT_TRUE(torch::equal(b.obs.tokens.select(1, 0), e.remainder(50) + 1)) << when;
  ASSERT_TRUE(torch::equal(b.next_obs.tokens, b.obs.tokens)) << when;
  ASSERT_TRUE((store.frame_stamps(store.next_rows(rows)) > store.frame_stamps(rows)).all().item<bool>()) << when;
}

using qwm::test_util::error_of;

TEST(PixelReplay, NextObservationIsTheNextRowAndEpisodeEndsAreStoredOnce) {
  PixelTransitionStore store(small_spec(), 40);
  const PixelDemo with_final = make_demo(0, 5, true), without_final = make_demo(1, 4, false);
  store.add_episode(with_final);
  store.add_episode(without_final);
  EXPECT_EQ(store.frames(), 6 + 5);  // T + 1 rows per episode, for both forms
  EXPECT_EQ(store.transitions(), 5 + 4);
  const auto rows = store.transition_rows();
  EXPECT_TRUE(torch::equal(rows, torch::tensor({0, 1, 2, 3, 4, 6, 7, 8, 9}, torch::kLong)));
  EXPECT_TRUE(torch::equal(store.next_rows(rows), rows + 1));
  const PixelBatch b = store.gather(rows);
  for (int64_t k = 0; k < 2; ++k) {
    // The next observation of row r is the frame stored in row r + 1, i.e. the demo's next frame.
    EXPECT_TRUE(torch::equal(b.next_obs.images[k].narrow(0, 0, 5), with_final.images[k].narrow(0, 1, 5)));
    EXPECT_TRUE(torch::equal(b.obs.images[k].narrow(0, 0, 5), with_final.images[k].narrow(0, 0, 5)));
    EXPECT_TRUE(torch::equal(b.next_obs.images[k].narrow(0, 5, 3), without_final.images[k].narrow(0, 1, 3)));
    // Without a final next observation the last frame is repeated (once, as row 10).
    EXPECT_TRUE(torch::equal(b.next_obs.images[k][8], without_final.images[k][3]));
    EXPECT_TRUE(torch::equal(b.obs.images[k].narrow(0, 1, 4), b.next_obs.images[k].narrow(0, 0, 4)));
  }
  EXPECT_TRUE(torch::equal(b.terminals, torch::tensor({0.f, 0.f, 0.f, 0.f, 1.f, 0.f, 0.f, 0.f, 1.f})));
  EXPECT_TRUE(torch::equal(b.obs.tokens[0], torch::tensor({1, 7, 0}, torch::kLong)));
  expect_consistent(store, "two demos");

  // The online path stores T + 1 frames for T transitions too.
  PixelTransitionStore online(small_spec(), 40);
  for (int64_t e = 0; e < 3; ++e) add_online_episode(online, 0, e, 4);
  EXPECT_EQ(online.frames(), 15);
  EXPECT_EQ(online.transitions(), 12);
  EXPECT_EQ(online.lost_transitions(), 0);
  EXPECT_TRUE(torch::equal(online.next_rows(online.transition_rows()), online.transition_rows() + 1));
  expect_consistent(online, "three online episodes");
}

TEST(PixelReplay, WrapAroundNeverLinksTwoEpisodes) {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> length(1, 9), kind(0, 2);
  int64_t episode = 0, seen = 0;
  for (int64_t capacity : {2, 7, 13, 30}) {
    PixelTransitionStore store(small_spec(), capacity);
    for (int round = 0; round < 40; ++round) {
      const int64_t steps = length(rng);
      const int choice = kind(rng);
      if (choice == 0 && steps + 1 <= capacity) {
        store.add_episode(make_demo(episode++, steps, steps % 2 == 0));
        expect_consistent(store, "after a bulk episode, capacity " + std::to_string(capacity));
      } else if (choice == 1) {
        const int64_t e = episode++;
        store.begin_episode(0, frame(e, 0));
        for (int64_t t = 0; t < steps; ++t) {
          store.add_step(0, action_of(e, t), 0.0, false, frame(e, t + 1));
          expect_consistent(store, "online step, capacity " + std::to_string(capacity));
        }
      } else {
        // Three envs writing interleaved episodes; each starts a new episode at random.
        int64_t current[3], step[3];
        for (int64_t s = 0; s < 3; ++s) {
          current[s] = episode++;
          step[s] = 0;
          store.begin_episode(s, frame(current[s], 0));
        }
        for (int64_t t = 0; t < 3 * steps; ++t) {
          const int64_t s = t % 3;
          if (kind(rng) == 0) {
            current[s] = episode++;
            step[s] = 0;
            store.begin_episode(s, frame(current[s], 0));
          } else {
            store.add_step(s, action_of(current[s], step[s]), 0.0, false, frame(current[s], step[s] + 1));
            ++step[s];
          }
          expect_consistent(store, "interleaved, capacity " + std::to_string(capacity));
        }
      }
      seen += store.transitions();
    }
    EXPECT_EQ(store.frames(), capacity);
    if (capacity == 2) {
      EXPECT_GT(store.lost_transitions(), 0);
    }
  }
  EXPECT_GT(seen, 500);
}

// Frame stacking: block j of k on the channel axis is the frame k - 1 - j steps back.
int64_t block_value(const torch::Tensor& images, int64_t row, int64_t block) {
  return images[row][0][0][3 * block].item<int64_t>();
}

TEST(PixelReplay, FrameStackingRepeatsTheFirstFrameAndStaysInItsEpisode) {
  PixelReplaySpec spec = small_spec();
  spec.frame_stack = 3;
  PixelTransitionStore store(spec, 100);
  store.add_episode(make_demo(4, 5, /*final=*/true));
  // Two envs writing episodes 7 and 8 interleaved.
  store.begin_episode(0, frame(7, 0));
  store.begin_episode(1, frame(8, 0));
  for (int64_t t = 0; t < 4; ++t)
    for (int64_t e : {7, 8}) store.add_step(e - 7, action_of(e, t), 0.0, false, frame(e, t + 1));
  const PixelBatch b = store.gather(store.transition_rows());
  ASSERT_EQ(b.size(), 5 + 4 + 4);
  ASSERT_EQ(b.obs.images[1].sizes(), (std::vector<int64_t>{13, kSize, kSize, 9}));
  for (int64_t i = 0; i < b.size(); ++i) {
    const int64_t e = b.obs.proprio[i][0].item<int64_t>(), t = b.obs.proprio[i][1].item<int64_t>();
    for (int64_t camera = 0; camera < 2; ++camera)
      for (int64_t j = 0; j < 3; ++j) {
        EXPECT_EQ(block_value(b.obs.images[camera], i, j), frame_value(e, std::max<int64_t>(0, t - 2 + j), camera))
            << "episode " << e << " step " << t << " block " << j;
        EXPECT_EQ(block_value(b.next_obs.images[camera], i, j), frame_value(e, std::max<int64_t>(0, t - 1 + j), camera))
            << "next of episode " << e << " step " << t << " block " << j;
      }
  }
}

TEST(PixelReplay, FrameStackingCutsLinksToOverwrittenFrames) {
  PixelReplaySpec spec = small_spec();
  spec.frame_stack = 4;
  PixelTransitionStore store(spec, 5);  // an episode of 9 steps overwrites its own first frames
  add_online_episode(store, 0, 3, 9);
  const PixelBatch b = store.gather(store.transition_rows());
  ASSERT_EQ(b.size(), 4);  // steps 5..8 start the transitions still stored
  for (int64_t i = 0; i < b.size(); ++i) {
    const int64_t t = b.obs.proprio[i][1].item<int64_t>();
    for (int64_t j = 0; j < 4; ++j) {  // frames before step 5 are gone: step 5 repeats in their place
      EXPECT_EQ(block_value(b.obs.images[0], i, j), frame_value(3, std::max<int64_t>(5, t - 3 + j), 0))
          << "step " << t << " block " << j;
    }
  }
}

TEST(PixelReplay, FrameHistoryStacksAsTheReplayDoes) {
  PixelReplaySpec spec = small_spec();
  spec.frame_stack = 3;
  PixelTransitionStore store(spec, 50);
  FrameHistory history(3);
  std::vector<models::PixelObservation> acted;  // what the agent saw at each step
  acted.push_back(history.start(frame(2, 0)));
  store.begin_episode(0, frame(2, 0));
  for (int64_t t = 0; t < 6; ++t) {
    store.add_step(0, action_of(2, t), 0.0, false, frame(2, t + 1));
    acted.push_back(history.push(frame(2, t + 1)));
  }
  const PixelBatch b = store.gather(store.transition_rows());
  for (int64_t t = 0; t < 6; ++t)
    for (int64_t camera = 0; camera < 2; ++camera) {
      EXPECT_TRUE(torch::equal(acted[t].images[camera], b.obs.images[camera][t])) << "step " << t;
      EXPECT_TRUE(torch::equal(acted[t + 1].images[camera], b.next_obs.images[camera][t])) << "step " << t + 1;
    }
  EXPECT_THROW(FrameHistory(0), std::invalid_argument);
}

TEST(PixelReplay, SymmetricSamplingSplitsEveryMinibatch) {
  PixelReplayBuffer replay(small_spec(), 100, 0.5);
  replay.set_offline({make_demo(0, 10, true, 1.f), make_demo(1, 12, true, 1.f), make_demo(2, 3, true, 1.f)});
  EXPECT_EQ(replay.offline().transitions(), 25);
  EXPECT_EQ(replay.offline().frames(), 28);
  EXPECT_EQ(replay.offline().capacity(), 28);
  auto generator = at::make_generator<at::CPUGeneratorImpl>(3);
  // Only demos so far: they fill the whole batch.
  EXPECT_EQ(replay.sample(16, 2, generator).rewards.sum().item<float>(), 32.f);
  for (int64_t e = 10; e < 12; ++e) {
    replay.begin_episode(0, frame(e, 0));
    for (int64_t t = 0; t < 20; ++t) replay.add_step(0, action_of(e, t), 0.0, false, frame(e, t + 1));
  }
  const PixelBatch batch = replay.sample(64, 5, generator);
  ASSERT_EQ(batch.size(), 320);
  ASSERT_EQ(batch.obs.images.size(), 2u);
  EXPECT_EQ(batch.obs.images[1].sizes(), (std::vector<int64_t>{320, kSize, kSize, 3}));
  EXPECT_EQ(batch.next_obs.proprio.sizes(), (std::vector<int64_t>{320, 2}));
  EXPECT_EQ(batch.obs.tokens.sizes(), (std::vector<int64_t>{320, 3}));
  const auto per_minibatch = batch.rewards.reshape({5, 64}).sum(1);
  EXPECT_TRUE(torch::equal(per_minibatch, torch::full({5}, 32.f))) << per_minibatch;
  EXPECT_EQ(batch.rewards[0].item<float>(), 1.f);   // offline rows first
  EXPECT_EQ(batch.rewards[63].item<float>(), 0.f);  // then online
  // Offline rows come from demo episodes 0..2, online rows from 10..11.
  const auto episodes = batch.obs.proprio.select(1, 0).reshape({5, 64});
  EXPECT_LE(episodes.narrow(1, 0, 32).max().item<float>(), 2.f);
  EXPECT_GE(episodes.narrow(1, 32, 32).min().item<float>(), 10.f);
  EXPECT_TRUE(torch::equal(batch.next_obs.proprio.select(1, 1), batch.obs.proprio.select(1, 1) + 1));

  PixelReplayBuffer quarter(small_spec(), 100, 0.25);
  quarter.set_offline({make_demo(0, 10, true, 1.f)});
  quarter.begin_episode(0, frame(5, 0));
  quarter.add_step(0, action_of(5, 0), 0.0, false, frame(5, 1));
  EXPECT_EQ(quarter.sample(256, 1, generator).rewards.sum().item<float>(), 64.f);

  PixelReplayBuffer empty(small_spec(), 10, 0.5);
  EXPECT_NE(error_of([&] { empty.sample(4, 1, generator); }).find("empty"), std::string::npos);
  empty.begin_episode(0, frame(0, 0));  // a first frame alone is no transition yet
  EXPECT_NE(error_of([&] { empty.sample(4, 1, generator); }).find("empty"), std::string::npos);
  empty.add_step(0, action_of(0, 0), 0.0, false, frame(0, 1));
  EXPECT_EQ(empty.sample(4, 1, generator).size(), 4);
}

TEST(PixelReplay, ACheckpointHoldsTheUsedRowsNotTheCapacity) {
  PixelTransitionStore store(small_spec(), 20000);
  add_online_episode(store, 0, 1, 4);
  torch::serialize::OutputArchive out;
  store.save(out, "r/");
  std::stringstream bytes;
  out.save_to(bytes);
  EXPECT_LT(static_cast<int64_t>(bytes.str().size()), store.bytes() / 100);  // 5 of 20,000 rows
}

TEST(PixelReplay, BytesPerTransition) {
  // Two 64 x 64 RGB cameras, 9 proprio values, 7-D actions, no tokens.
  EXPECT_EQ(bytes_per_transition(64, 2, 9), 24681);
  EXPECT_EQ(2 * 64 * 64 * 3, 24576);
  EXPECT_EQ(100000 * bytes_per_transition(64, 2, 9), 2468100000LL);
  EXPECT_LT(100000 * bytes_per_transition(64, 2, 9), 3000000000LL);
  EXPECT_EQ(bytes_per_transition(64, 2, 9, 7, 32), 24937);
  PixelReplaySpec spec = small_spec();
  EXPECT_EQ(bytes_per_transition(spec), bytes_per_transition(kSize, 2, 2, 1, 3));
  // The formula is what the store really allocates.
  PixelTransitionStore store(spec, 17);
  EXPECT_EQ(store.bytes(), 17 * bytes_per_transition(spec));
  spec.image_size = 64;
  spec.proprio_dim = 9;
  spec.action_dim = 7;
  spec.max_tokens = 0;
  EXPECT_EQ(PixelTransitionStore(spec, 100).bytes(), 100 * 24681);
}

TEST(PixelReplay, ErrorsNameWhatIsWrong) {
  PixelTransitionStore store(small_spec(), 20);
  EXPECT_NE(error_of([&] { store.add_step(0, action_of(0, 0), 0.0, false, frame(0, 1)); }).find("begin_episode"),
            std::string::npos);
  auto bad = frame(0, 0);
  bad.images[1] = bad.images[1].to(torch::kFloat32);
  EXPECT_NE(error_of([&] { store.begin_episode(0, bad); }).find("eye_in_hand_rgb"), std::string::npos);
  auto long_tokens = frame(0, 0);
  long_tokens.tokens = torch::tensor({1, 2, 3, 4}, torch::kLong);
  EXPECT_NE(error_of([&] { store.begin_episode(0, long_tokens); }).find("max_tokens"), std::string::npos);
  PixelDemo short_demo = make_demo(0, 5, true);
  short_demo.images[0] = short_demo.images[0].narrow(0, 0, 3);
  EXPECT_NE(error_of([&] { store.add_episode(short_demo); }).find("frames"), std::string::npos);
  EXPECT_NE(error_of([&] { store.add_episode(make_demo(0, 25, true)); }).find("capacity"), std::string::npos);
  EXPECT_THROW(PixelTransitionStore(small_spec(), 1), std::invalid_argument);
  EXPECT_EQ(store.frames(), 0);
}

TEST(PixelReplay, SampledBatchesFeedTheMultiCameraEncoder) {
  PixelReplaySpec spec = small_spec();
  spec.image_size = 16;
  PixelReplayBuffer replay(spec, 50, 0.5);
  PixelDemo demo;
  demo.images = {torch::randint(0, 256, {9, 16, 16, 3}).to(torch::kUInt8), torch::randint(0, 256, {9, 16, 16, 3}).to(torch::kUInt8)};
  demo.proprio = torch::randn({9, 2});
  demo.actions = torch::randn({8, 1});
  demo.rewards = torch::zeros({8});
  demo.dones = torch::zeros({8});
  demo.tokens = torch::tensor({4, 2}, torch::kLong);
  replay.set_offline({demo});
  auto generator = at::make_generator<at::CPUGeneratorImpl>(1);
  const PixelBatch batch = replay.sample(10, 1, generator);
  models::MultiCameraEncoderOptions options;
  options.cameras = spec.cameras;
  options.encoder.image_size = 16;
  options.proprio_dim = 2;
  options.vocab_size = 8;
  models::MultiCameraEncoder encoder(options);
  EXPECT_EQ(encoder->forward(batch.obs).sizes(), (std::vector<int64_t>{10, 2 * 50 + 2 + 16}));
  torch::NoGradGuard no_grad;
  EXPECT_EQ(encoder->forward(batch.next_obs).sizes(), (std::vector<int64_t>{10, 2 * 50 + 2 + 16}));
}

TEST(PixelReplay, ResizeImagesAveragesAreas) {
  auto images = torch::zeros({2, 4, 4, 3}, torch::kUInt8);
  images.narrow(1, 0, 2).narrow(2, 0, 2).fill_(100);  // top-left 2 x 2 block
  images[0][0][0].fill_(200);
  const auto resized = resize_images(images, 2);
  ASSERT_EQ(resized.sizes(), (std::vector<int64_t>{2, 2, 2, 3}));
  EXPECT_EQ(resized[0][0][0][0].item<uint8_t>(), 125);  // (200 + 3 * 100) / 4
  EXPECT_EQ(resized[1][0][0][0].item<uint8_t>(), 100);
  EXPECT_EQ(resized[1][1][1][0].item<uint8_t>(), 0);
  EXPECT_TRUE(torch::equal(resize_images(images, 4), images));
}

}  // namespace
}  // namespace qwm

namespace qwm {
namespace {

TEST(PixelReplay, SampleIntoReusesTheBatchStorage) {
  PixelReplayBuffer replay(small_spec(), 100, 0.5);
  replay.set_offline({make_demo(0, 10, true, 1.f)});
  for (int64_t e = 10; e < 12; ++e) {
    replay.begin_episode(e - 10, frame(e, 0));
    for (int64_t t = 0; t < 8; ++t) replay.add_step(e - 10, action_of(e, t), 0.0, false, frame(e, t + 1));
  }
  auto generator = at::make_generator<at::CPUGeneratorImpl>(4);
  PixelBatch out;
  replay.sample_into(16, 3, generator, out);
  ASSERT_EQ(out.size(), 48);
  const void* storage = out.obs.images[0].data_ptr();
  replay.sample_into(16, 3, generator, out);
  EXPECT_EQ(out.obs.images[0].data_ptr(), storage);  // reused, not reallocated
  EXPECT_TRUE(torch::equal(out.rewards.reshape({3, 16}).sum(1), torch::full({3}, 8.f)));
  EXPECT_TRUE(torch::equal(out.next_obs.proprio.select(1, 1), out.obs.proprio.select(1, 1) + 1));
  // The same draws as sample() with the same seed.
  auto a = at::make_generator<at::CPUGeneratorImpl>(9), b = at::make_generator<at::CPUGeneratorImpl>(9);
  replay.sample_into(16, 3, a, out);
  const PixelBatch fresh = replay.sample(16, 3, b);
  EXPECT_TRUE(torch::equal(out.obs.images[1], fresh.obs.images[1]));
  EXPECT_TRUE(torch::equal(out.next_obs.images[0], fresh.next_obs.images[0]));
  EXPECT_TRUE(torch::equal(out.obs.tokens, fresh.obs.tokens));
  // Another batch size reallocates.
  replay.sample_into(8, 1, generator, out);
  EXPECT_EQ(out.size(), 8);
  PixelBatch wrong = allocate_pixel_batch(small_spec(), 4);
  EXPECT_THROW(replay.online().gather_into(replay.online().transition_rows().narrow(0, 0, 5), wrong), std::invalid_argument);
}

}  // namespace
}  // namespace qwm
