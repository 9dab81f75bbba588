// QAM, Q-learning with adjoint matching (Li and Levine 2026; ColinQiyangLi/qam agents/qam.py). A
// base flow learns by BC; a second flow (the fine-tuned velocity) is trained by adjoint matching
// (qwm/baseline_losses.h) so that its memoryless SDE samples base(a|s) exp(beta Q(s, a)), with a
// Polyak copy of the base as the adjoint's base and the target critics' mean as Q, over
// K = flow.sampling_steps steps. Acting integrates the fine-tuned velocity's ODE (K Euler steps)
// from noise; so does the TD target's next action.
#include <torch/torch.h>

#include "models/flow_policy.h"
#include "qwm/agent_base.h"
#include "qwm/baseline_losses.h"
#include "qwm/torchscript_export.h"

namespace qwm {
namespace {

class QAM : public detail::AgentBase {
 public:
  QAM(const RunConfig& config, int64_t state_dim, int64_t action_dim)
      : AgentBase(config, state_dim, action_dim), qam_(config.qam) {
    base_ = make_flow(config.flow);
    slow_base_ = base_->clone_ema();
    slow_base_->to(device_);
    fine_ = make_flow(config.flow);  // its own initialisation, as in the reference code
    sampler_ = std::make_unique<search::FlowSampler>(fine_);
    base_optimizer_ = std::make_unique<torch::optim::Adam>(base_->parameters(), torch::optim::AdamOptions(config.train.lr));
    fine_optimizer_ = std::make_unique<torch::optim::Adam>(fine_->parameters(), torch::optim::AdamOptions(config.train.lr));
  }

  std::string kind() const override { return "qam"; }

  torch::Tensor act(const torch::Tensor& obs, ActMode) override {
    c10::InferenceMode guard;
    return fine_->sample(obs.to(device_, torch::kFloat32), 1, generator_).squeeze(1);
  }

  torch::Tensor td_target(const Batch& minibatch) override {
    torch::NoGradGuard no_grad;
    const Batch b = on_device(minibatch);
    const auto next_actions = fine_->sample(b.next_obs, 1, generator_).squeeze(1);
    return bootstrap_min_pair(b, next_actions);
  }

  Metrics update_policy(const Batch& minibatch) override {
    const Batch b = on_device(minibatch);
    const auto flow_loss = base_->bc_loss(b.obs, b.actions, generator_);
    step(*base_optimizer_, flow_loss, base_->parameters());
    models::ema_update(slow_base_, base_, train_.tau);
    auto velocity_of = [](models::FlowPolicy& flow) {
      return [flow](const torch::Tensor& s, const torch::Tensor& x, const torch::Tensor& t) mutable {
        return flow->velocity(s, x, t);
      };
    };
    // Q' at the clipped action (its gradient is 0 outside the box, as the reference code's).
    const ActionValue q = [this](const torch::Tensor& s, const torch::Tensor& a) {
      return target_critic_->mean(s, a.clamp(-1.0, 1.0));
    };
    const auto adjoint_loss = adjoint_matching_loss(velocity_of(fine_), velocity_of(slow_base_), q, b.obs, action_dim_,
                                                    fine_->options().sampling_steps, qam_.beta, generator_);
    step(*fine_optimizer_, adjoint_loss, fine_->parameters());
    return {{"flow_loss", flow_loss.item<double>()}, {"adjoint_loss", adjoint_loss.item<double>()}};
  }

  search::ActionSampler& search_sampler() override { return *sampler_; }


  // act() as TorchScript: the fine-tuned flow's integration from noise [B, A] (act_from_noise);
  // forward(obs) draws the noise with torch.randn.
  void export_policy(const std::string& path, const ExportMetadata& metadata) override {
    export_flow_policy("QamPolicy", *fine_, path, metadata);
  }

 private:
  Parts own_parts() const override {
    return {{{"qam/base", base_.ptr().get()},
             {"qam/slow_base", slow_base_.ptr().get()},
             {"qam/fine", fine_.ptr().get()}},
            {{"qam/base_optimizer", base_optimizer_.get()},
             {"qam/fine_optimizer", fine_optimizer_.get()}}};
  }

  void step(torch::optim::Optimizer& optimizer, const torch::Tensor& loss, const std::vector<torch::Tensor>& parameters) {
    optimizer.zero_grad();
    loss.backward();
    if (qam_.grad_clip > 0) torch::nn::utils::clip_grad_norm_(parameters, qam_.grad_clip);
    optimizer.step();
  }

  QamConfig qam_;
  models::FlowPolicy base_{nullptr}, slow_base_{nullptr}, fine_{nullptr};
  std::unique_ptr<torch::optim::Adam> base_optimizer_, fine_optimizer_;
  std::unique_ptr<search::FlowSampler> sampler_;
};

}  // namespace

std::unique_ptr<Agent> make_qam(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return std::make_unique<QAM>(config, state_dim, action_dim);
}

}  // namespace qwm
