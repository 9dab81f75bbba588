// The search over pixel states with the real pixel adapters (video world model, encoder-fed
// critic and sampler): the batched kernel agrees with the node-by-node reference, makes one call
// of each model per depth for the whole layer, and the world model's images are the root frame
// plus the predicted change.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "models/critic_ensemble.h"
#include "models/pixel_encoder.h"
#include "models/video_world_model.h"
#include "search/adapters.h"
#include "search/pixel_adapters.h"
#include "search/reference_search.h"
#include "search/tree_search.h"
#include "toy_models.h"

namespace qwm::search {
namespace {

constexpr int64_t kSize = 16, kProprio = 3, kActions = 2;

models::VideoWorldModel small_world_model() {
  models::VideoWorldModelOptions o;
  o.cameras = {"agentview_rgb", "eye_in_hand_rgb"};
  o.autoencoder.image_size = kSize;
  o.autoencoder.width = 8;
  o.autoencoder.downsamples = 1;
  o.autoencoder.latent_channels = 2;
  o.proprio_dim = kProprio;
  o.action_dim = kActions;
  o.vocab_size = 5;
  o.width = 8;
  o.groups = 4;
  o.condition_dim = 16;
  o.action_hidden = 16;
  torch::manual_seed(4);
  models::VideoWorldModel model(o);
  torch::NoGradGuard no_grad;  // an untrained model predicts no motion: give it some
  for (auto& p : model->parameters()) p.add_(torch::randn_like(p) * 0.05);
  return model;
}

models::MultiCameraEncoder small_encoder() {
  models::MultiCameraEncoderOptions o;
  o.encoder.image_size = kSize;
  o.encoder.conv_channels = 4;
  o.encoder.conv_layers = 2;
  o.encoder.feature_dim = 4;
  o.proprio_dim = kProprio;
  o.vocab_size = 5;
  o.instruction_dim = 3;
  return models::MultiCameraEncoder(o);
}

models::PixelObservation root_observation(int64_t batch) {
  models::PixelObservation obs;
  for (int c = 0; c < 2; ++c)
    obs.images.push_back(torch::randint(0, 256, {batch, kSize, kSize, 3}, torch::TensorOptions().dtype(torch::kUInt8)));
  obs.proprio = torch::randn({batch, kProprio});
  obs.tokens = torch::tensor({{1, 2, 0}, {3, 4, 4}}, torch::kLong).narrow(0, 0, batch);
  return obs;
}

// The same n candidates at every state (so the order nodes are visited in cannot matter).
struct FixedCandidates : ActionSampler {
  torch::Tensor table = torch::tensor({{0.5f, -0.2f}, {-0.7f, 0.1f}, {0.2f, 0.9f}});
  int calls = 0;
  torch::Tensor sample(const State& states, int64_t n, at::Generator&) override {
    ++calls;
    const auto rows = table.index_select(0, torch::arange(n, torch::kLong) % table.size(0));
    return rows.unsqueeze(0).expand({states.batch_size(), n, kActions}).contiguous();
  }
};

// Counts the calls an ingredient receives.
struct CountingWorldModel : WorldModel {
  WorldModel* inner;
  int calls = 0;
  explicit CountingWorldModel(WorldModel* w) : inner(w) {}
  State step(const State& s, const torch::Tensor& a, int64_t k, at::Generator& g) override {
    ++calls;
    return inner->step(s, a, k, g);
  }
  bool is_deterministic() const override { return inner->is_deterministic(); }
};
struct CountingCritic : Critic {
  Critic* inner;
  int calls = 0;
  explicit CountingCritic(Critic* c) : inner(c) {}
  torch::Tensor q(const State& s, const torch::Tensor& a) override {
    ++calls;
    return inner->q(s, a);
  }
};

struct PixelModels {
  models::MultiCameraEncoder encoder = small_encoder();
  models::VideoWorldModel world_model = small_world_model();
  FixedCandidates table;
  EnsembleCritic feature_critic{
      models::CriticEnsemble(models::CriticEnsembleOptions{encoder->feature_dim(), kActions, 3, {16, 16}})};
  PixelStateLayout layout{2};
  PixelFeatureSampler sampler{encoder, &table, layout};
  PixelFeatureCritic critic{encoder, &feature_critic, layout};
  VideoWorldModelAdapter world{world_model, /*deterministic=*/true};

  SearchModels models() { return {&sampler, &world, &critic, nullptr}; }
};

TEST(PixelSearch, BatchedKernelAgreesWithTheReferenceOnPixelStates) {
  PixelModels m;
  c10::InferenceMode guard;
  const State root = make_pixel_root(m.world_model, root_observation(2));
  for (int64_t beam : {int64_t{0}, int64_t{2}}) {
    SearchParams p;
    p.n = 3, p.k = 2, p.depth = 2, p.beam = beam, p.n_leaf = 2;
    auto g1 = toy::make_generator(3), g2 = toy::make_generator(3);
    const auto batched = TreeSearch(p, m.models()).search(root, g1);
    const auto reference = ReferenceSearch(p, m.models()).search(root, g2);
    EXPECT_TRUE(torch::allclose(batched.scores.to(torch::kDouble), reference.scores.to(torch::kDouble), 1e-4, 1e-5))
        << "beam " << beam << "\n" << batched.scores << "\n" << reference.scores;
    EXPECT_TRUE(torch::equal(batched.index, reference.index)) << "beam " << beam;
  }
}

TEST(PixelSearch, OneCallOfEachModelPerDepthForTheWholeLayer) {
  PixelModels m;
  CountingWorldModel world(&m.world);
  CountingCritic critic(&m.critic);
  c10::InferenceMode guard;
  const State root = make_pixel_root(m.world_model, root_observation(2));
  SearchParams p;
  p.n = 3, p.k = 2, p.depth = 3, p.beam = 2;
  auto generator = toy::make_generator(1);
  m.table.calls = 0;
  TreeSearch(p, {&m.sampler, &world, &critic, nullptr}).search(root, generator);
  EXPECT_EQ(world.calls, p.depth);
  EXPECT_EQ(m.table.calls, p.depth + 1);
  EXPECT_EQ(critic.calls, p.depth + 1);
}

TEST(PixelSearch, WorldModelImagesAreTheRootFramePlusThePredictedChange) {
  PixelModels m;
  VideoWorldModelAdapter sampling(m.world_model, /*deterministic=*/false);
  c10::InferenceMode guard;
  const auto obs = root_observation(2);
  const State root = make_pixel_root(m.world_model, obs);
  ASSERT_EQ(root.size(), m.layout.members());
  EXPECT_TRUE(torch::equal(root[m.layout.image(1)], obs.images[1].to(torch::kFloat32)));
  auto generator = toy::make_generator(2);
  const State next = sampling.step(root, torch::zeros({2, kActions}), 3, generator);
  ASSERT_EQ(next[PixelStateLayout::kLatents].sizes(), (std::vector<int64_t>{2, 3, 4, 8, 8}));
  const auto latents = next[PixelStateLayout::kLatents].flatten(0, 1);
  const auto decoded = m.world_model->decode(latents);
  for (int64_t c = 0; c < 2; ++c) {
    const auto expected = models::predicted_frames(root[m.layout.root_image(c)].repeat_interleave(3, 0),
                                                   root[m.layout.root_decoded(c)].repeat_interleave(3, 0), decoded[c]);
    EXPECT_TRUE(torch::allclose(next[m.layout.image(c)].flatten(0, 1), expected)) << "camera " << c;
    EXPECT_TRUE(torch::equal(next[m.layout.root_image(c)][0][2], root[m.layout.root_image(c)][0]));  // carried down
  }
  EXPECT_FALSE(torch::allclose(next[PixelStateLayout::kLatents][0][0], next[PixelStateLayout::kLatents][0][1]))
      << "K samples of a stochastic world model should differ";
  EXPECT_THROW(sampling.step(State(torch::zeros({2, 3})), torch::zeros({2, kActions}), 1, generator),
               std::invalid_argument);
}

}  // namespace
}  // namespace qwm::search
