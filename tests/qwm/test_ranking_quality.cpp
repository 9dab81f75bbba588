// Ranking quality (`qwm diagnose --ranking`, docs/search.md "Ranking quality"): Spearman on samples
// worked by hand, and the two bounds on the reach toy: a model that is the simulator ranks the
// candidates exactly as the simulator does, the identity model not at all.
#include <ATen/CPUGeneratorImpl.h>
#include <gtest/gtest.h>

#include <cmath>

#include "qwm/agent.h"
#include "qwm/ranking_quality.h"
#include "qwm/run_config.h"
#include "qwm/world_model_bounds.h"

namespace qwm {
namespace {

TEST(RankingQuality, SpearmanOfSamplesWorkedByHand) {
  EXPECT_DOUBLE_EQ(spearman_correlation({1, 2, 3, 4}, {10, 20, 30, 45}), 1);
  EXPECT_DOUBLE_EQ(spearman_correlation({1, 2, 3, 4}, {4, 3, 2, 1}), -1);
  EXPECT_DOUBLE_EQ(spearman_correlation({1, 2, 3}, {5, 5, 5}), 0);  // no spread: no ranking
  // Ties take their mean rank: ranks (0.5, 0.5, 2) against (0, 1, 2), r = 1.5 / sqrt(1.5 * 2).
  EXPECT_NEAR(spearman_correlation({1, 1, 2}, {1, 2, 3}), std::sqrt(3.0) / 2, 1e-12);
  EXPECT_THROW(spearman_correlation({1}, {1}), std::invalid_argument);
}

// The noise ladder keeps the policy's own sample first and perturbs the others more the further
// down the list they are, inside the action box.
TEST(RankingQuality, TheNoiseLadderWidensTheCandidatesStepByStep) {
  auto g = at::make_generator<at::CPUGeneratorImpl>(3);
  const auto candidates = torch::full({5, 4000}, 0.25, torch::kDouble);
  const auto widened = noise_ladder(candidates, 0.4, g);
  EXPECT_TRUE(widened[0].equal(candidates[0]));
  EXPECT_LE(widened.abs().max().item<double>(), 1);
  for (int64_t i = 1; i < 5; ++i)  // std 0.1 i, measured on 4,000 draws (clamping at 1 barely bites)
    EXPECT_NEAR((widened[i] - candidates[i]).std().item<double>(), 0.1 * static_cast<double>(i), 0.01) << "row " << i;
  EXPECT_DOUBLE_EQ(noise_ladder(torch::full({2, 1}, 5.0, torch::kDouble), 0.0, g)[1].item<double>(), 1);  // clamped
}

TEST(RankingQuality, TheSimulatorRanksLikeTheSimulatorAndTheIdentityNotAtAll) {
  const auto config = load_run_config({std::string(QWM_SOURCE_DIR) + "/configs/reach1d/rlpd.yaml"}, {});
  auto agent = make_agent(config, 2, 1);  // untrained: its critic still values states differently
  const auto make_env = task_env_factory(config);
  SimulatorWorldModel oracle(make_env(), config.replay.obs_keys), same(make_env(), config.replay.obs_keys);
  IdentityWorldModel identity;
  RankingOptions options;
  options.episodes = 2;
  options.every = 3;
  options.candidates = 6;
  const auto exact = measure_ranking(*agent, same, oracle, make_env, config.replay.obs_keys, options);
  ASSERT_GT(exact.states - exact.tied_states, 0);
  EXPECT_DOUBLE_EQ(exact.spearman, 1);
  EXPECT_DOUBLE_EQ(exact.top1, 1);
  EXPECT_DOUBLE_EQ(exact.regret, 0);
  EXPECT_DOUBLE_EQ(exact.difference_error, 0);
  EXPECT_DOUBLE_EQ(exact.model_mse, 0);
  const auto blind = measure_ranking(*agent, identity, oracle, make_env, config.replay.obs_keys, options);
  EXPECT_EQ(blind.states, exact.states);
  EXPECT_DOUBLE_EQ(blind.spearman, 0);  // every candidate's predicted next state is the same state
  EXPECT_GT(blind.copy_mse, 0);
  EXPECT_DOUBLE_EQ(blind.model_mse, blind.copy_mse);
  EXPECT_GE(blind.regret, 0);
}

// With rollouts the candidates are judged by their Monte-Carlo returns in the real env: that truth
// does not depend on the model under test, the exact model ranks by it as the oracle does, and the
// identity model, whose next states are all the state itself, not at all.
TEST(RankingQuality, ReturnsJudgeTheCriticWhateverTheModel) {
  const auto config = load_run_config({std::string(QWM_SOURCE_DIR) + "/configs/reach1d/rlpd.yaml"}, {});
  const auto make_env = task_env_factory(config);
  RankingOptions options;
  options.episodes = 2;
  options.every = 2;
  options.candidates = 6;
  options.rollouts = 2;
  options.rollout_horizon = 40;
  auto measure = [&](search::WorldModel& model) {
    auto agent = make_agent(config, 2, 1);  // the same seed: the same rollouts
    SimulatorWorldModel oracle(make_env(), config.replay.obs_keys);
    return measure_ranking(*agent, model, oracle, make_env, config.replay.obs_keys, options);
  };
  SimulatorWorldModel same(make_env(), config.replay.obs_keys);
  IdentityWorldModel identity;
  const auto exact = measure(same), blind = measure(identity);
  ASSERT_GT(exact.return_states, 0) << "no state whose candidates' returns differ";
  EXPECT_LE(exact.return_states, exact.states);
  EXPECT_EQ(blind.return_states, exact.return_states);
  EXPECT_DOUBLE_EQ(blind.critic_return_spearman, exact.critic_return_spearman);
  EXPECT_DOUBLE_EQ(blind.oracle_return_spearman, exact.oracle_return_spearman);
  EXPECT_DOUBLE_EQ(blind.return_split_spearman, exact.return_split_spearman);
  EXPECT_LE(std::abs(exact.return_split_spearman), 1);
  EXPECT_DOUBLE_EQ(exact.model_return_spearman, exact.oracle_return_spearman);
  EXPECT_DOUBLE_EQ(blind.model_return_spearman, 0);
  EXPECT_GE(exact.critic_return_regret, 0);
  EXPECT_GT(exact.mean_return, 0);
  EXPECT_LE(exact.mean_return, 1);
  options.rollout_horizon = 0;
  EXPECT_THROW(measure(same), std::invalid_argument);
}

}  // namespace
}  // namespace qwm
