// DSRL, noise-aliased form (Wagenmaker et al. 2025; ajwagen/dsrl, and ColinQiyangLi/qam
// agents/dsrl.py): the flow policy is steered through its input noise. A tanh-Gaussian SAC actor
// pi_W(w | s) (the actor.* section) picks the noise w, scaled to [-noise_scale, noise_scale]; a
// slowly moving copy of the BC flow decodes it into the action a = flow'(s, w). Two critics:
// Q^A(s, a), the shared ensemble, by TD on the executed actions with a' = flow'(s', w'), w' ~ pi_W;
// Q^W(s, w), distilled member by member to Q^A(s, flow'(s, w)) at w ~ N(0, I). pi_W maximises Q^W.
#include <fmt/format.h>

#include "models/critic_ensemble.h"
#include "models/flow_policy.h"
#include "models/gaussian_actor.h"
#include "models/random.h"
#include "qwm/agent_base.h"
#include "qwm/torchscript_export.h"

namespace qwm {
namespace {

class DSRL : public detail::AgentBase {
 public:
  DSRL(const RunConfig& config, int64_t state_dim, int64_t action_dim)
      : AgentBase(config, state_dim, action_dim), dsrl_(config.dsrl) {
    flow_ = make_flow(config.flow);
    decoder_ = flow_->clone_ema();
    decoder_->to(device_);
    auto actor_options = config.actor;
    actor_options.state_dim = state_dim;
    actor_options.action_dim = action_dim;  // the noise has the action's size
    actor_options.validate();
    noise_actor_ = models::GaussianActor(actor_options);
    noise_actor_->to(device_);
    auto critic_options = config.critic;
    critic_options.state_dim = state_dim;
    critic_options.action_dim = action_dim;
    noise_critic_ = models::CriticEnsemble(critic_options);
    noise_critic_->to(device_);
    sampler_ = std::make_unique<search::NoiseSpaceSampler>(noise_actor_, decoder_, dsrl_.noise_scale);
    flow_optimizer_ = std::make_unique<torch::optim::Adam>(flow_->parameters(), torch::optim::AdamOptions(config.train.lr));
    actor_optimizer_ = std::make_unique<torch::optim::Adam>(noise_actor_->parameters(), torch::optim::AdamOptions(config.train.lr));
    noise_critic_optimizer_ =
        std::make_unique<torch::optim::Adam>(noise_critic_->parameters(), torch::optim::AdamOptions(config.train.lr));
  }

  std::string kind() const override { return "dsrl"; }

  // Sample: a noise draw of pi_W; Eval: its mode; both decoded by the flow.
  torch::Tensor act(const torch::Tensor& obs, ActMode mode) override {
    c10::InferenceMode guard;
    const auto s = obs.to(device_, torch::kFloat32);
    const auto w = mode == ActMode::Eval ? noise_actor_->mode(s) : noise_actor_->sample(s, 1, generator_).actions.squeeze(1);
    return decode(s, w * dsrl_.noise_scale);
  }

  torch::Tensor td_target(const Batch& minibatch) override {
    torch::NoGradGuard no_grad;
    const Batch b = on_device(minibatch);
    const auto w = noise_actor_->sample(b.next_obs, 1, generator_).actions.squeeze(1) * dsrl_.noise_scale;
    return bootstrap_min_pair(b, decode(b.next_obs, w));
  }

  // The Q^A step, then one distillation step of Q^W towards Q^A at decoded Gaussian noise.
  std::pair<torch::Tensor, torch::Tensor> value_step(const Batch& b) override {
    auto result = critic_step(b, td_target(b));
    const auto w = models::standard_normal({b.size(), action_dim_}, b.obs.options(), generator_);
    torch::Tensor target;
    {
      torch::NoGradGuard no_grad;
      target = critic_->forward(b.obs, decode(b.obs, w));  // [E, B]
    }
    const auto loss = (noise_critic_->forward(b.obs, w) - target).pow(2).mean();
    noise_critic_optimizer_->zero_grad();
    loss.backward();
    noise_critic_optimizer_->step();
    return result;
  }

  Metrics update_policy(const Batch& minibatch) override {
    const Batch b = on_device(minibatch);
    const auto flow_loss = flow_->bc_loss(b.obs, b.actions, generator_);
    flow_optimizer_->zero_grad();
    flow_loss.backward();
    flow_optimizer_->step();
    models::polyak_update(*decoder_, *flow_, train_.tau);
    const auto drawn = noise_actor_->sample(b.obs, 1, generator_);
    const auto log_prob = drawn.log_prob.squeeze(1);
    const auto q = noise_critic_->mean(b.obs, drawn.actions.squeeze(1) * dsrl_.noise_scale);
    const auto actor_loss = (temperature() * log_prob - q).mean();
    actor_optimizer_->zero_grad();
    actor_loss.backward();
    actor_optimizer_->step();
    const auto entropy = temperature_step(log_prob);
    return {{"flow_loss", flow_loss.item<double>()},
            {"actor_loss", actor_loss.item<double>()},
            {"entropy", entropy.item<double>()},
            {"temperature", temperature().item<double>()}};
  }

  search::ActionSampler& search_sampler() override { return *sampler_; }


  // act(obs, Eval) as TorchScript: the decoder's integration from the actor's scaled mode noise.
  void export_policy(const std::string& path, const ExportMetadata& metadata) override {
    TorchScriptWriter writer("DsrlPolicy");
    writer.add_mlp("actor", noise_actor_->trunk());
    writer.add_flow_sampler("flow", *decoder_);
    writer.add_method(fmt::format(R"(def forward(self, obs: Tensor) -> Tensor:
    noise = {:.17g} * torch.tanh(self.actor(obs).narrow(-1, 0, {}))
    return self.flow(obs, noise.unsqueeze(1)).squeeze(1)
)", dsrl_.noise_scale, action_dim_));
    writer.save(path, metadata);
  }

 private:
  Parts own_parts() const override {
    return {{{"dsrl/flow", flow_.ptr().get()},
             {"dsrl/decoder", decoder_.ptr().get()},
             {"dsrl/noise_actor", noise_actor_.ptr().get()},
             {"dsrl/noise_critic", noise_critic_.ptr().get()}},
            {{"dsrl/flow_optimizer", flow_optimizer_.get()},
             {"dsrl/actor_optimizer", actor_optimizer_.get()},
             {"dsrl/noise_critic_optimizer", noise_critic_optimizer_.get()}}};
  }

  // The action of noise w [B, A] at s [B, S]: [B, A].
  torch::Tensor decode(const torch::Tensor& s, const torch::Tensor& w) {
    return decoder_->sample_from_noise(s, w.unsqueeze(1)).squeeze(1);
  }

  DsrlConfig dsrl_;
  models::FlowPolicy flow_{nullptr}, decoder_{nullptr};
  models::GaussianActor noise_actor_{nullptr};
  models::CriticEnsemble noise_critic_{nullptr};
  std::unique_ptr<torch::optim::Adam> flow_optimizer_, actor_optimizer_, noise_critic_optimizer_;
  std::unique_ptr<search::NoiseSpaceSampler> sampler_;
};

}  // namespace

std::unique_ptr<Agent> make_dsrl(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return std::make_unique<DSRL>(config, state_dim, action_dim);
}

}  // namespace qwm
