#include "search/pixel_adapters.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <stdexcept>

namespace qwm::search {

namespace {

void require_layout(const State& states, const PixelStateLayout& layout, const char* who) {
  if (states.size() != layout.members())
    throw std::invalid_argument(fmt::format("{}: a pixel state of {} cameras has {} members, got {}", who,
                                            layout.cameras, layout.members(), states.size()));
}

// Features [B, F] of the node observations, as the agent acts: eval mode, no gradient.
torch::Tensor features(models::MultiCameraEncoder& encoder, const State& states, const PixelStateLayout& layout) {
  const bool was_training = encoder->is_training();
  encoder->eval();
  auto out = encoder->forward(layout.observation(states), /*detach=*/true);
  if (was_training) encoder->train();
  return out;
}

}  // namespace

models::PixelObservation PixelStateLayout::observation(const State& states) const {
  models::PixelObservation obs;
  for (int64_t c = 0; c < cameras; ++c) obs.images.push_back(states[image(c)]);
  obs.proprio = states[kProprio];
  if (states[kTokens].size(1) > 0) obs.tokens = states[kTokens];
  return obs;
}

State make_pixel_root(models::VideoWorldModel& model, const models::PixelObservation& obs) {
  const PixelStateLayout layout{model->options().streams()};
  const auto encoded = model->encode(obs);
  const auto decoded = model->decode(encoded.latents);
  std::vector<torch::Tensor> members(layout.members());
  members[PixelStateLayout::kLatents] = encoded.latents;
  members[PixelStateLayout::kProprio] = encoded.proprio;
  members[PixelStateLayout::kTokens] =
      encoded.tokens.defined() ? encoded.tokens.to(torch::kLong)
                               : torch::zeros({encoded.batch_size(), 0}, encoded.latents.options().dtype(torch::kLong));
  for (int64_t c = 0; c < layout.cameras; ++c) {
    const auto image = obs.images[c].to(encoded.latents.device(), torch::kFloat32);
    members[layout.image(c)] = image;
    members[layout.root_image(c)] = image;
    members[layout.root_decoded(c)] = decoded[c];
  }
  return State(std::move(members));
}

PixelFeatureSampler::PixelFeatureSampler(models::MultiCameraEncoder encoder, ActionSampler* inner,
                                         PixelStateLayout layout)
    : encoder_(std::move(encoder)), inner_(inner), layout_(layout) {
  if (inner_ == nullptr) throw std::invalid_argument("PixelFeatureSampler: no inner sampler");
}

torch::Tensor PixelFeatureSampler::sample(const State& states, int64_t n, at::Generator& generator) {
  require_layout(states, layout_, "PixelFeatureSampler");
  return inner_->sample(State(features(encoder_, states, layout_)), n, generator);
}

PixelFeatureCritic::PixelFeatureCritic(models::MultiCameraEncoder encoder, Critic* inner, PixelStateLayout layout)
    : encoder_(std::move(encoder)), inner_(inner), layout_(layout) {
  if (inner_ == nullptr) throw std::invalid_argument("PixelFeatureCritic: no inner critic");
}

torch::Tensor PixelFeatureCritic::q(const State& states, const torch::Tensor& actions) {
  require_layout(states, layout_, "PixelFeatureCritic");
  return inner_->q(State(features(encoder_, states, layout_)), actions);
}

Critic::Estimate PixelFeatureCritic::q_with_spread(const State& states, const torch::Tensor& actions) {
  require_layout(states, layout_, "PixelFeatureCritic");
  return inner_->q_with_spread(State(features(encoder_, states, layout_)), actions);
}

VideoWorldModelAdapter::VideoWorldModelAdapter(models::VideoWorldModel model, bool deterministic)
    : model_(std::move(model)), deterministic_(deterministic), layout_{model_->options().streams()} {}

State VideoWorldModelAdapter::step(const State& states, const torch::Tensor& actions, int64_t k,
                                   at::Generator& generator) {
  require_layout(states, layout_, "VideoWorldModelAdapter");
  const int64_t b = states.batch_size();
  const auto& tokens = states[PixelStateLayout::kTokens];
  const models::VideoState now{states[PixelStateLayout::kLatents], states[PixelStateLayout::kProprio],
                               tokens.size(1) > 0 ? tokens : torch::Tensor()};
  const auto next = model_->sample_next(now, actions, k, generator, 0, deterministic_ ? 0.0 : 1.0);
  const auto decoded = model_->decode(next.latents);
  const State carried = states.repeat_interleave(k);  // [B k, ...]: tokens and the root's members
  std::vector<torch::Tensor> members = carried.tensors;
  members[PixelStateLayout::kLatents] = next.latents;
  members[PixelStateLayout::kProprio] = next.proprio;
  for (int64_t c = 0; c < layout_.cameras; ++c) {
    members[layout_.image(c)] =
        models::predicted_frames(carried[layout_.root_image(c)], carried[layout_.root_decoded(c)], decoded[c]);
  }
  return State(std::move(members)).unflatten_batch({b, k});
}

}  // namespace qwm::search
