// QSM, Q-score matching (Psenka et al. 2024; the usable version in ColinQiyangLi/qam
// agents/dcgql.py): the policy's score at noisy actions is trained to match beta grad_a Q, next to
// a behaviour-cloning term, and the policy is sampled with a clip after every step. Written here
// on the flow-matching policy through the noise prediction its velocity implies (qsm_loss in
// qwm/baseline_losses.h); the critic's action gradient comes from the target critics' mean, as in
// the reference code. Acts with one flow sample (the configs set flow.clip_each_step).
#include <torch/torch.h>

#include "models/flow_policy.h"
#include "models/random.h"
#include "qwm/agent_base.h"
#include "qwm/baseline_losses.h"
#include "qwm/torchscript_export.h"

namespace qwm {
namespace {

class QSM : public detail::AgentBase {
 public:
  QSM(const RunConfig& config, int64_t state_dim, int64_t action_dim)
      : AgentBase(config, state_dim, action_dim), qsm_(config.qsm) {
    flow_ = make_flow(config.flow);
    sampler_ = std::make_unique<search::FlowSampler>(flow_);
    flow_optimizer_ = std::make_unique<torch::optim::Adam>(flow_->parameters(), torch::optim::AdamOptions(config.train.lr));
  }

  std::string kind() const override { return "qsm"; }

  torch::Tensor act(const torch::Tensor& obs, ActMode) override {
    c10::InferenceMode guard;
    return flow_->sample(obs.to(device_, torch::kFloat32), 1, generator_).squeeze(1);
  }

  torch::Tensor td_target(const Batch& minibatch) override {
    torch::NoGradGuard no_grad;
    const Batch b = on_device(minibatch);
    const auto next_actions = flow_->sample(b.next_obs, 1, generator_).squeeze(1);
    return bootstrap_min_pair(b, next_actions);
  }

  Metrics update_policy(const Batch& minibatch) override {
    const Batch b = on_device(minibatch);
    const auto x0 = models::standard_normal(b.actions.sizes(), b.actions.options(), generator_);
    const auto t = models::standard_uniform({b.size(), 1}, b.actions.options(), generator_);
    const auto x_t = ((1.0 - t) * x0 + t * b.actions).detach().requires_grad_(true);
    const auto dq = torch::autograd::grad({target_critic_->mean(b.obs, x_t).sum()}, {x_t})[0];
    const auto loss = qsm_loss(flow_->velocity(b.obs, x_t.detach(), t), x_t, t, x0, dq, qsm_.beta, qsm_.bc_weight);
    flow_optimizer_->zero_grad();
    loss.total.backward();
    flow_optimizer_->step();
    return {{"flow_loss", loss.total.item<double>()},
            {"bc_loss", loss.bc.item<double>()},
            {"score_loss", loss.score.item<double>()}};
  }

  search::ActionSampler& search_sampler() override { return *sampler_; }


  // act() as TorchScript: the flow's integration from noise [B, A] (act_from_noise); forward(obs)
  // draws the noise with torch.randn.
  void export_policy(const std::string& path, const ExportMetadata& metadata) override {
    export_flow_policy("QsmPolicy", *flow_, path, metadata);
  }

 private:
  Parts own_parts() const override {
    return {{{"qsm/flow", flow_.ptr().get()}},
            {{"qsm/flow_optimizer", flow_optimizer_.get()}}};
  }

  QsmConfig qsm_;
  models::FlowPolicy flow_{nullptr};
  std::unique_ptr<torch::optim::Adam> flow_optimizer_;
  std::unique_ptr<search::FlowSampler> sampler_;
};

}  // namespace

std::unique_ptr<Agent> make_qsm(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return std::make_unique<QSM>(config, state_dim, action_dim);
}

}  // namespace qwm
