#pragma once
// Adapters from the models/ modules to the search interfaces. They read member 0 of a State
// (the state vector [B, S]); pixel states need their own adapters over every member.
#include <torch/types.h>

#include <cstdint>
#include <string>

#include "models/critic_ensemble.h"
#include "models/dynamics_model.h"
#include "models/edit_policy.h"
#include "models/flow_policy.h"
#include "models/gaussian_actor.h"
#include "search/interfaces.h"

namespace qwm::search {

// n draws of the tanh-Gaussian actor (RLPD).
class GaussianActorSampler : public ActionSampler {
 public:
  explicit GaussianActorSampler(models::GaussianActor actor) : actor_(std::move(actor)) {}
  torch::Tensor sample(const State& states, int64_t n, at::Generator& generator) override;

 private:
  models::GaussianActor actor_;
};

// expo.proposal: what EXPO's sampler proposes at every node (design/SEARCH.md).
enum class ExpoProposal {
  Edited,         // n base-policy samples, each edited (default)
  BaseAndEdited,  // ceil(n/2) base samples followed by the edits of the first floor(n/2)
  Otf,            // each candidate is the OTF argmax of its own otf_draws base + edited draws
};
ExpoProposal parse_expo_proposal(const std::string& text);  // "edited", "base_and_edited", "otf"
std::string to_string(ExpoProposal proposal);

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

// The residual-MLP world model (deterministic, Gaussian head or ensemble).
class DynamicsWorldModel : public WorldModel {
 public:
  explicit DynamicsWorldModel(models::DynamicsModel model) : model_(std::move(model)) {}
  State step(const State& states, const torch::Tensor& actions, int64_t k,
             at::Generator& generator) override;
  bool is_deterministic() const override { return model_->is_deterministic(); }

 private:
  models::DynamicsModel model_;
};

// How the search reduces the ensemble's E values of Q(s, a).
enum class CriticReduction { Mean, Min, Max };
CriticReduction parse_critic_reduction(const std::string& text);  // "mean", "min", "max"
std::string to_string(CriticReduction reduction);

class EnsembleCritic : public Critic {
 public:
  explicit EnsembleCritic(models::CriticEnsemble ensemble,
                          CriticReduction reduction = CriticReduction::Mean)
      : ensemble_(std::move(ensemble)), reduction_(reduction) {}
  torch::Tensor q(const State& states, const torch::Tensor& actions) override;

 private:
  models::CriticEnsemble ensemble_;
  CriticReduction reduction_;
};

}  // namespace qwm::search
