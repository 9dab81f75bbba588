// RLPD (Ball et al. 2023): SAC with a 10-critic ensemble, min of a random pair for the TD target,
// auto-tuned temperature, symmetric sampling and a high UTD ratio.
#include <fmt/format.h>

#include "models/gaussian_actor.h"
#include "qwm/agent_base.h"
#include "qwm/torchscript_export.h"

namespace qwm {
namespace {

class RLPD : public detail::AgentBase {
 public:
  RLPD(const RunConfig& config, int64_t state_dim, int64_t action_dim)
      : AgentBase(config, state_dim, action_dim) {
    auto options = config.actor;
    options.state_dim = state_dim;
    options.action_dim = action_dim;
    options.validate();
    actor_ = models::GaussianActor(options);
    actor_->to(device_);
    sampler_ = std::make_unique<search::GaussianActorSampler>(actor_);
    actor_optimizer_ = std::make_unique<torch::optim::Adam>(actor_->parameters(),
                                                            torch::optim::AdamOptions(config.train.lr));
  }

  std::string kind() const override { return "rlpd"; }

  torch::Tensor act(const torch::Tensor& obs, ActMode mode) override {
    c10::InferenceMode guard;
    const auto s = obs.to(device_, torch::kFloat32);
    if (mode == ActMode::Eval) return actor_->mode(s);
    return actor_->sample(s, 1, generator_).actions.squeeze(1);
  }

  torch::Tensor td_target(const Batch& minibatch) override {
    torch::NoGradGuard no_grad;
    const Batch b = on_device(minibatch);
    const auto next = actor_->sample(b.next_obs, 1, generator_);
    const auto next_actions = next.actions.squeeze(1);
    auto next_q = target_critic_->min_of_random_subset(b.next_obs, next_actions, 2, generator_);
    if (train_.backup_entropy) next_q = next_q - temperature() * next.log_prob.squeeze(1);
    return bootstrap(b, next_q);
  }

  Metrics update_policy(const Batch& minibatch) override {
    const Batch b = on_device(minibatch);
    const auto drawn = actor_->sample(b.obs, 1, generator_);
    const auto actions = drawn.actions.squeeze(1);
    const auto log_prob = drawn.log_prob.squeeze(1);
    torch::Tensor loss;
    {
      const models::FrozenParameters critic_weights(*critic_);  // only the actor learns from Q here
      loss = (temperature() * log_prob - critic_->mean(b.obs, actions)).mean();
      actor_optimizer_->zero_grad();
      loss.backward();
    }
    actor_optimizer_->step();
    const auto entropy = temperature_step(log_prob);
    return {{"actor_loss", loss.item<double>()},
            {"entropy", entropy.item<double>()},
            {"temperature", temperature().item<double>()}};
  }

  search::ActionSampler& search_sampler() override { return *sampler_; }


  // forward(obs [B, S]) -> tanh(mean) [B, A]: the deterministic actor, as act(obs, Eval).
  void export_policy(const std::string& path, const ExportMetadata& metadata) override {
    TorchScriptWriter writer("RlpdPolicy");
    writer.add_mlp("actor", actor_->trunk());
    writer.add_method(fmt::format(R"(def forward(self, obs: Tensor) -> Tensor:
    return torch.tanh(self.actor(obs).narrow(-1, 0, {}))
)", action_dim_));
    writer.save(path, metadata);
  }

 private:
  Parts own_parts() const override {
    return {{{"rlpd/actor", actor_.ptr().get()}},
            {{"rlpd/actor_optimizer", actor_optimizer_.get()}}};
  }

  models::GaussianActor actor_{nullptr};
  std::unique_ptr<torch::optim::Adam> actor_optimizer_;
  std::unique_ptr<search::GaussianActorSampler> sampler_;
};

}  // namespace

std::unique_ptr<Agent> make_rlpd(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return std::make_unique<RLPD>(config, state_dim, action_dim);
}

}  // namespace qwm
