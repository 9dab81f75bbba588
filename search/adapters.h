#pragma once
// Adapters from the models/ modules to the search interfaces. They read member 0 of a State
// (the state vector [B, S]); pixel states need their own adapters over every member.
#include <torch/types.h>

#include <cstdint>
#include <string>

#include "models/critic_ensemble.h"
#include "models/dynamics_model.h"
#include "models/edit_policy.h"
#include "models/ezv2_model.h"
#include "models/flow_policy.h"
#include "models/gaussian_actor.h"
#include "models/mlp.h"
#include "models/tdmpc2_model.h"
#include "models/value_net.h"
#include "search/interfaces.h"
#include "search/adapter_params.h"

namespace qwm::search {

// n draws of the tanh-Gaussian actor (RLPD).
class GaussianActorSampler : public ActionSampler {
 public:
  explicit GaussianActorSampler(models::GaussianActor actor) : actor_(std::move(actor)) {}
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override;

 private:
  models::GaussianActor actor_;
};

// EXPO's on-the-fly sampler: flow base policy + edit policy; `otf` scores with `critic`.
class ExpoSampler : public ActionSampler {
 public:
  // `critic` is needed (non-null, outliving the sampler) only for ExpoProposal::Otf.
  ExpoSampler(models::FlowPolicy base, models::EditPolicy edit, ExpoProposal proposal,
              Critic* critic = nullptr, int64_t otf_draws = 8);
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override;
  ExpoProposal proposal() const { return proposal_; }
  int64_t otf_draws() const { return otf_draws_; }

 private:
  models::FlowPolicy base_;
  models::EditPolicy edit_;
  ExpoProposal proposal_;
  Critic* critic_;
  int64_t otf_draws_;
};

// n draws of a flow policy (IDQL, AWR): Euler integration of n noise draws.
class FlowSampler : public ActionSampler {
 public:
  explicit FlowSampler(models::FlowPolicy flow) : flow_(std::move(flow)) {}
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override;

 private:
  models::FlowPolicy flow_;
};

// DSRL's policy: n noise draws w of a tanh-Gaussian actor, scaled by noise_scale, decoded by the
// flow's Euler integration from w.
class NoiseSpaceSampler : public ActionSampler {
 public:
  NoiseSpaceSampler(models::GaussianActor noise_actor, models::FlowPolicy decoder, double noise_scale)
      : noise_actor_(std::move(noise_actor)), decoder_(std::move(decoder)), noise_scale_(noise_scale) {}
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override;

 private:
  models::GaussianActor noise_actor_;
  models::FlowPolicy decoder_;
  double noise_scale_;
};

// n draws of FQL's one-step policy: clip(mu([s, z]), -1, 1) with z ~ N(0, I) of the action's size.
class OneStepPolicySampler : public ActionSampler {
 public:
  explicit OneStepPolicySampler(models::MLP policy);
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override;

 private:
  models::MLP policy_;
  int64_t action_dim_;
};

// The residual-MLP world model (deterministic, Gaussian head or ensemble).
class DynamicsWorldModel : public WorldModel {
 public:
  explicit DynamicsWorldModel(models::DynamicsModel model) : model_(std::move(model)) {}
  State step(const State& states, const torch::Tensor& actions, int64_t k,
             at::Generator& generator) override;
  bool is_deterministic() const override { return model_->is_deterministic(); }
  const models::DynamicsModel& model() const { return model_; }

 private:
  models::DynamicsModel model_;
};

class EnsembleCritic : public Critic {
 public:
  // `generator` (outliving the critic) drives the random pair of MinPair, which needs one; a
  // reduction with `target` set reduces `target` (the Polyak copy of `online`), which it then needs.
  explicit EnsembleCritic(models::CriticEnsemble online,
                          CriticReduction reduction = CriticReduction::mean(),
                          at::Generator* generator = nullptr,
                          models::CriticEnsemble target = nullptr);
  torch::Tensor q(const State& states, const torch::Tensor& actions) override;
  // q as configured, spread = the std over all E members (unbiased), from one ensemble pass.
  Estimate q_with_spread(const State& states, const torch::Tensor& actions) override;
  const CriticReduction& reduction() const { return reduction_; }
  // The ensemble that reduction() reduces (the target one for target_*): qwm export writes it.
  const models::CriticEnsemble& ensemble() const { return ensemble_; }

 private:
  torch::Tensor reduce(const torch::Tensor& members, const torch::Tensor& spread) const;

  models::CriticEnsemble ensemble_;
  CriticReduction reduction_;
  at::Generator* generator_;
};

// A state value V(s) as the search's critic (the `awr` baseline, docs/search.md "Search with V"):
// q(s, a) = V(s) for every action, so the root's own term ties and the ranking comes from the
// predicted states below it (depth >= 1); no spread.
class ValueCritic : public Critic {
 public:
  explicit ValueCritic(models::ValueNet value) : value_(std::move(value)) {}
  torch::Tensor q(const State& states, const torch::Tensor& actions) override;
  bool reads_actions() const override { return false; }

 private:
  models::ValueNet value_;
};

// TD-MPC2's latent model as the planner's ingredients (agent tdmpc2, docs/training.md "TD-MPC2").
// The agent's MPPI plans over latent states [B, L]; with `observations`, the sampler and the critic
// take observations [B, S] and encode them first (the Agent's search_sampler and search_critic).
class TdMpc2Prior : public ActionSampler {  // n draws of the policy prior
 public:
  TdMpc2Prior(models::TdMpc2Model model, bool observations) : model_(std::move(model)), observations_(observations) {}
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override;

 private:
  models::TdMpc2Model model_;
  bool observations_;
};

class TdMpc2Dynamics : public WorldModel {  // z' = next(z, a), deterministic
 public:
  explicit TdMpc2Dynamics(models::TdMpc2Model model) : model_(std::move(model)) {}
  State step(const State& states, const torch::Tensor& actions, int64_t k, at::Generator& generator) override;
  bool is_deterministic() const override { return true; }

 private:
  models::TdMpc2Model model_;
};

// The mean of two Q heads drawn at random (TD-MPC2's planning value), from `generator`; spread:
// the std over every head.
class TdMpc2Critic : public Critic {
 public:
  TdMpc2Critic(models::TdMpc2Model model, bool observations, at::Generator* generator);
  torch::Tensor q(const State& states, const torch::Tensor& actions) override;
  Estimate q_with_spread(const State& states, const torch::Tensor& actions) override;

 private:
  torch::Tensor latent(const State& states);
  models::TdMpc2Model model_;
  bool observations_;
  at::Generator* generator_;
};

class TdMpc2Reward : public RewardModel {  // the reward head's decoded two-hot, latent states
 public:
  explicit TdMpc2Reward(models::TdMpc2Model model) : model_(std::move(model)) {}
  torch::Tensor reward(const State& states, const torch::Tensor& actions) override;

 private:
  models::TdMpc2Model model_;
};

// EfficientZero V2's latent model as the Gumbel search's ingredients (agent ezv2, docs/training.md
// "EfficientZero V2"). The search runs over latent states [B, L]; with `observations`, the sampler
// and the critic take observations [B, S] and represent them first (the Agent's search_sampler and
// search_critic).
class EzV2Sampler : public ActionSampler {  // n draws of the policy head
 public:
  EzV2Sampler(models::EzV2Model model, bool observations) : model_(std::move(model)), observations_(observations) {}
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override;

 private:
  models::EzV2Model model_;
  bool observations_;
};

class EzV2Dynamics : public WorldModel {  // z' = next(z, a), deterministic
 public:
  explicit EzV2Dynamics(models::EzV2Model model) : model_(std::move(model)) {}
  State step(const State& states, const torch::Tensor& actions, int64_t k, at::Generator& generator) override;
  bool is_deterministic() const override { return true; }

 private:
  models::EzV2Model model_;
};

// Latent states: q(z, a) = V(z), the value of the node the search evaluates (its action is not
// read). Observations: Q(s, a) = r(z') + discount V(z') with z' = next(represent(s), a).
class EzV2Critic : public Critic {
 public:
  EzV2Critic(models::EzV2Model model, bool observations, double discount)
      : model_(std::move(model)), observations_(observations), discount_(discount) {}
  torch::Tensor q(const State& states, const torch::Tensor& actions) override;
  bool reads_actions() const override { return observations_; }

 private:
  models::EzV2Model model_;
  bool observations_;
  double discount_;
};

class EzV2Reward : public RewardModel {  // r(next(z, a)): EZ-V2 reads the reward off the predicted state
 public:
  explicit EzV2Reward(models::EzV2Model model) : model_(std::move(model)) {}
  torch::Tensor reward(const State& states, const torch::Tensor& actions) override;
  // r(next): `next` must come from the same model's dynamics (EzV2Dynamics), as in the agent's search.
  torch::Tensor reward_given_next(const State& states, const torch::Tensor& actions, const State& next) override;

 private:
  models::EzV2Model model_;
};

}  // namespace qwm::search
