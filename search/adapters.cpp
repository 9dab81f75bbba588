#include "search/adapters.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include "models/random.h"

#include <stdexcept>

namespace qwm::search {
namespace {

const torch::Tensor& state_vector(const State& states, const char* who) {
  if (states.size() != 1) {
    throw std::invalid_argument(fmt::format(
        "{}: expected a state with one tensor [B, S], got {} tensors (pixel states need an "
        "adapter that reads every member)",
        who, states.size()));
  }
  return states[0];
}

}  // namespace

torch::Tensor GaussianActorSampler::sample(const State& states, int64_t n,
                                           at::Generator& generator) {
  return actor_->sample(state_vector(states, "GaussianActorSampler"), n, generator).actions;
}

ExpoSampler::ExpoSampler(models::FlowPolicy base, models::EditPolicy edit, ExpoProposal proposal,
                         Critic* critic, int64_t otf_draws)
    : base_(std::move(base)),
      edit_(std::move(edit)),
      proposal_(proposal),
      critic_(critic),
      otf_draws_(otf_draws) {
  if (proposal_ == ExpoProposal::Otf && critic_ == nullptr) {
    throw std::invalid_argument("ExpoSampler: expo.proposal = otf needs a critic to score draws");
  }
  if (otf_draws_ < 1) {
    throw std::invalid_argument(
        fmt::format("ExpoSampler: otf_draws = {}: must be >= 1", otf_draws_));
  }
}

torch::Tensor ExpoSampler::sample(const State& states, int64_t n, at::Generator& generator) {
  const auto& s = state_vector(states, "ExpoSampler");
  const int64_t batch = s.size(0);
  switch (proposal_) {
    case ExpoProposal::Edited:
      return edit_->edit(s, base_->sample(s, n, generator), generator).edited;
    case ExpoProposal::BaseAndEdited: {
      const int64_t edits = n / 2;
      const auto base = base_->sample(s, n - edits, generator);
      if (edits == 0) return base;
      const auto edited = edit_->edit(s, base.narrow(1, 0, edits), generator).edited;
      return torch::cat({base, edited}, 1);
    }
    case ExpoProposal::Otf: {
      // Candidate i: otf_draws base samples and their edits, the best by Q of those 2 * draws.
      const int64_t m = otf_draws_;
      const auto base = base_->sample(s, n * m, generator).view({batch, n, m, -1});
      const auto edited = edit_->edit(s, base.flatten(1, 2), generator).edited.view_as(base);
      const auto draws = torch::cat({base, edited}, 2);  // [B, n, 2m, A]
      const int64_t a_dim = draws.size(3);
      const State repeated = states.repeat_interleave(n * 2 * m);
      const auto q = critic_->q(repeated, draws.reshape({-1, a_dim})).view({batch, n, 2 * m});
      const auto best = q.argmax(2);  // [B, n]
      return draws.gather(2, best.view({batch, n, 1, 1}).expand({batch, n, 1, a_dim})).squeeze(2);
    }
  }
  throw std::logic_error("ExpoSampler: invalid proposal");
}

torch::Tensor FlowSampler::sample(const State& states, int64_t n, at::Generator& generator) {
  return flow_->sample(state_vector(states, "FlowSampler"), n, generator);
}

torch::Tensor NoiseSpaceSampler::sample(const State& states, int64_t n, at::Generator& generator) {
  const auto& s = state_vector(states, "NoiseSpaceSampler");
  return decoder_->sample_from_noise(s, noise_actor_->sample(s, n, generator).actions * noise_scale_);
}

OneStepPolicySampler::OneStepPolicySampler(models::MLP policy)
    : policy_(std::move(policy)), action_dim_(policy_->options().output_dim) {
  if (policy_->options().input_dim <= action_dim_)
    throw std::invalid_argument("OneStepPolicySampler: the policy's input must be [state, noise of the action size]");
}

torch::Tensor OneStepPolicySampler::sample(const State& states, int64_t n, at::Generator& generator) {
  const auto& s = state_vector(states, "OneStepPolicySampler");
  const int64_t batch = s.size(0);
  const auto noise = models::standard_normal({batch, n, action_dim_}, s.options(), generator);
  const auto input = torch::cat({s.unsqueeze(1).expand({batch, n, s.size(1)}), noise}, 2);
  return policy_->forward(input).clamp(-1.0, 1.0);
}

torch::Tensor ValueCritic::q(const State& states, const torch::Tensor& actions) {
  const auto& s = state_vector(states, "ValueCritic");
  if (actions.defined() && (actions.dim() != 2 || actions.size(0) != s.size(0)))  // undefined: reads_actions()
    throw std::invalid_argument(fmt::format("ValueCritic: expected actions [{}, A], got {} rows", s.size(0),
                                            actions.dim() > 0 ? actions.size(0) : 0));
  return value_->forward(s);
}

State DynamicsWorldModel::step(const State& states, const torch::Tensor& actions, int64_t k,
                               at::Generator& generator) {
  return State(model_->sample(state_vector(states, "DynamicsWorldModel"), actions, k, generator));
}

EnsembleCritic::EnsembleCritic(models::CriticEnsemble online, CriticReduction reduction,
                               at::Generator* generator, models::CriticEnsemble target)
    : ensemble_(reduction.target ? std::move(target) : std::move(online)),
      reduction_(reduction),
      generator_(generator) {
  if (reduction_.kind == CriticReduction::Kind::MinPair && generator_ == nullptr)
    throw std::invalid_argument(fmt::format("EnsembleCritic: critic = {} needs a generator", to_string(reduction_)));
  if (ensemble_.is_empty())
    throw std::invalid_argument(fmt::format("EnsembleCritic: critic = {} needs the {} ensemble", to_string(reduction_),
                                            reduction_.target ? "target" : "online"));
}

torch::Tensor EnsembleCritic::reduce(const torch::Tensor& members, const torch::Tensor& spread) const {
  switch (reduction_.kind) {
    case CriticReduction::Kind::Mean: return members.mean(0);
    case CriticReduction::Kind::Min: return members.amin(0);
    case CriticReduction::Kind::Max: return members.amax(0);
    case CriticReduction::Kind::Lcb: return members.mean(0) - reduction_.k * spread;
    case CriticReduction::Kind::MinPair: break;
  }
  throw std::logic_error("EnsembleCritic: reduce does not handle min2");
}

torch::Tensor EnsembleCritic::q(const State& states, const torch::Tensor& actions) {
  const auto& s = state_vector(states, "EnsembleCritic");
  switch (reduction_.kind) {
    case CriticReduction::Kind::Mean: return ensemble_->mean(s, actions);
    case CriticReduction::Kind::MinPair:
      return ensemble_->min_of_random_subset(s, actions, 2, *generator_);
    case CriticReduction::Kind::Lcb: {
      const auto members = ensemble_->forward(s, actions);
      return reduce(members, members.std(0));
    }
    default: return reduce(ensemble_->forward(s, actions), torch::Tensor());
  }
}

Critic::Estimate EnsembleCritic::q_with_spread(const State& states, const torch::Tensor& actions) {
  const auto& s = state_vector(states, "EnsembleCritic");
  const auto members = ensemble_->forward(s, actions);  // [E, B]
  const auto spread = members.std(0);
  if (reduction_.kind != CriticReduction::Kind::MinPair) return {reduce(members, spread), spread};
  // The random pair, drawn as min_of_random_subset draws it, from the members already computed.
  const auto pair = models::random_subset(ensemble_->ensemble_size(), 2, members.device(), *generator_);
  return {members.index_select(0, pair).amin(0), spread};
}

torch::Tensor TdMpc2Prior::sample(const State& states, int64_t n, at::Generator& generator) {
  auto z = state_vector(states, "TdMpc2Prior");
  if (observations_) z = model_->encode(z);
  const auto repeated = z.unsqueeze(1).expand({z.size(0), n, z.size(1)});
  return model_->prior(repeated, generator).actions;
}

State TdMpc2Dynamics::step(const State& states, const torch::Tensor& actions, int64_t k, at::Generator&) {
  const auto next = model_->next(state_vector(states, "TdMpc2Dynamics"), actions);
  return State(next.unsqueeze(1).expand({next.size(0), k, next.size(1)}).contiguous());
}

TdMpc2Critic::TdMpc2Critic(models::TdMpc2Model model, bool observations, at::Generator* generator)
    : model_(std::move(model)), observations_(observations), generator_(generator) {
  if (generator_ == nullptr) throw std::invalid_argument("TdMpc2Critic needs a generator (its random pair of heads)");
}

torch::Tensor TdMpc2Critic::latent(const State& states) {
  const auto& x = state_vector(states, "TdMpc2Critic");
  return observations_ ? model_->encode(x) : x;
}

torch::Tensor TdMpc2Critic::q(const State& states, const torch::Tensor& actions) {
  return model_->q_of_random_pair(latent(states), actions, /*target=*/false, /*take_min=*/false, *generator_);
}

Critic::Estimate TdMpc2Critic::q_with_spread(const State& states, const torch::Tensor& actions) {
  const auto z = latent(states);
  const auto all = model_->two_hot().decode(model_->q_logits(z, actions));  // [E, B]
  return {model_->q_of_random_pair(z, actions, false, false, *generator_), all.std(0)};
}

torch::Tensor TdMpc2Reward::reward(const State& states, const torch::Tensor& actions) {
  return model_->two_hot().decode(model_->reward_logits(state_vector(states, "TdMpc2Reward"), actions));
}

torch::Tensor EzV2Sampler::sample(const State& states, int64_t n, at::Generator& generator) {
  auto z = state_vector(states, "EzV2Sampler");
  if (observations_) z = model_->represent(z);
  return model_->policy(z).sample(n, generator);
}

State EzV2Dynamics::step(const State& states, const torch::Tensor& actions, int64_t k, at::Generator&) {
  const auto next = model_->next(state_vector(states, "EzV2Dynamics"), actions);
  return State(next.unsqueeze(1).expand({next.size(0), k, next.size(1)}).contiguous());
}

torch::Tensor EzV2Critic::q(const State& states, const torch::Tensor& actions) {
  const auto& x = state_vector(states, "EzV2Critic");
  if (!observations_) return model_->value(x);
  const auto next = model_->next(model_->represent(x), actions);
  return model_->reward(next) + discount_ * model_->value(next);
}

torch::Tensor EzV2Reward::reward(const State& states, const torch::Tensor& actions) {
  return model_->reward(model_->next(state_vector(states, "EzV2Reward"), actions));
}

torch::Tensor EzV2Reward::reward_given_next(const State&, const torch::Tensor&, const State& next) {
  return model_->reward(state_vector(next, "EzV2Reward"));
}

}  // namespace qwm::search
