#include "search/adapters.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <cctype>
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

std::string lower(std::string text) {
  for (auto& c : text) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return text;
}

}  // namespace

torch::Tensor GaussianActorSampler::sample(const State& states, int64_t n,
                                           at::Generator& generator) {
  return actor_->sample(state_vector(states, "GaussianActorSampler"), n, generator).actions;
}

ExpoProposal parse_expo_proposal(const std::string& text) {
  const auto t = lower(text);
  if (t == "edited") return ExpoProposal::Edited;
  if (t == "base_and_edited") return ExpoProposal::BaseAndEdited;
  if (t == "otf") return ExpoProposal::Otf;
  throw std::invalid_argument(fmt::format(
      "unknown expo.proposal '{}': valid names are edited, base_and_edited, otf", text));
}

std::string to_string(ExpoProposal proposal) {
  switch (proposal) {
    case ExpoProposal::Edited: return "edited";
    case ExpoProposal::BaseAndEdited: return "base_and_edited";
    case ExpoProposal::Otf: return "otf";
  }
  throw std::logic_error("to_string: invalid ExpoProposal");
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

State DynamicsWorldModel::step(const State& states, const torch::Tensor& actions, int64_t k,
                               at::Generator& generator) {
  return State(model_->sample(state_vector(states, "DynamicsWorldModel"), actions, k, generator));
}

CriticReduction parse_critic_reduction(const std::string& text) {
  const auto t = lower(text);
  if (t == "mean") return CriticReduction::Mean;
  if (t == "min") return CriticReduction::Min;
  if (t == "max") return CriticReduction::Max;
  throw std::invalid_argument(
      fmt::format("unknown critic reduction '{}': valid names are mean, min, max", text));
}

std::string to_string(CriticReduction reduction) {
  switch (reduction) {
    case CriticReduction::Mean: return "mean";
    case CriticReduction::Min: return "min";
    case CriticReduction::Max: return "max";
  }
  throw std::logic_error("to_string: invalid CriticReduction");
}

torch::Tensor EnsembleCritic::q(const State& states, const torch::Tensor& actions) {
  const auto& s = state_vector(states, "EnsembleCritic");
  switch (reduction_) {
    case CriticReduction::Mean: return ensemble_->mean(s, actions);
    case CriticReduction::Min: return ensemble_->forward(s, actions).amin(0);
    case CriticReduction::Max: return ensemble_->forward(s, actions).amax(0);
  }
  throw std::logic_error("EnsembleCritic: invalid reduction");
}

}  // namespace qwm::search
