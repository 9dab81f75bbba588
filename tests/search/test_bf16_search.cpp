// The tree search with compute.dtype bfloat16 (docs/performance.md, "bfloat16 world model in the
// search"): the critic ensemble and the world model multiply in bf16, and one decision on a fixed
// toy (random networks of the paper's shapes at a small width, fixed seeds) picks what float32
// picks, with scores within 5 % of their spread (best - worst candidate; measured: 2.2 %).
#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <string>

#include "search/adapters.h"
#include "search/tree_search.h"

namespace qwm::search {
namespace {

constexpr int64_t kState = 19, kAction = 7, kRoots = 8;

struct Networks {
  models::CriticEnsemble critic{nullptr};
  models::GaussianActor actor{nullptr};
  models::DynamicsModel dynamics{nullptr};
  Networks() {
    torch::manual_seed(0);
    models::CriticEnsembleOptions c;  // LayerNorm and ReLU, as the paper's
    c.state_dim = kState, c.action_dim = kAction, c.ensemble_size = 4, c.hidden_sizes = {64, 64, 64};
    critic = models::CriticEnsemble(c);
    models::GaussianActorOptions g;
    g.state_dim = kState, g.action_dim = kAction, g.hidden_sizes = {64, 64};
    actor = models::GaussianActor(g);
    models::DynamicsModelOptions d;  // deterministic residual MLP
    d.state_dim = kState, d.action_dim = kAction, d.hidden_sizes = {64, 64, 64};
    dynamics = models::DynamicsModel(d);
  }
  void set_compute_dtype(c10::ScalarType dtype) {
    critic->network()->set_compute_dtype(dtype);
    dynamics->set_compute_dtype(dtype);
  }
};

SearchResult decide(Networks& nets, c10::ScalarType dtype, const State& roots) {
  nets.set_compute_dtype(dtype);
  GaussianActorSampler sampler(nets.actor);
  DynamicsWorldModel world(nets.dynamics);
  EnsembleCritic critic(nets.critic);
  SearchParams params;  // the paper's N 8, D 4, J 1, N_leaf 8; K 8 collapsed (deterministic)
  at::Generator generator = at::detail::createCPUGenerator(7);
  return TreeSearch(params, SearchModels{&sampler, &world, &critic, nullptr}).search(roots, generator);
}

TEST(Bfloat16Search, OneDecisionPicksWhatFloat32PicksWithScoresWithinFivePercentOfTheirSpread) {
  Networks nets;
  const State roots(torch::randn({kRoots, kState}));
  const SearchResult f32 = decide(nets, torch::kFloat32, roots);
  const SearchResult b16 = decide(nets, torch::kBFloat16, roots);
  ASSERT_TRUE(torch::equal(b16.candidates, f32.candidates)) << "the actor stays float32: the same candidates";
  const torch::Tensor spread = std::get<0>(f32.scores.max(1)) - std::get<0>(f32.scores.min(1));  // [B]
  const torch::Tensor gap = (b16.scores - f32.scores).abs().amax(1);
  RecordProperty("max_gap_over_spread", std::to_string((gap / spread).max().item<double>()));  // --gtest_output=xml
  EXPECT_TRUE((gap <= 0.05 * spread).all().item<bool>()) << "score gap " << gap << " spread " << spread;
  EXPECT_TRUE((gap > 0).any().item<bool>()) << "bf16 mode must really multiply in bf16";
  EXPECT_TRUE(torch::equal(b16.index, f32.index)) << "bf16 " << b16.index << " float32 " << f32.index;
  // Wherever the picks could differ, bf16's pick scores within the bound of float32's best.
  const torch::Tensor picked = f32.scores.gather(1, b16.index.unsqueeze(1)).squeeze(1);
  EXPECT_TRUE((std::get<0>(f32.scores.max(1)) - picked <= 0.05 * spread).all().item<bool>());
}

}  // namespace
}  // namespace qwm::search
