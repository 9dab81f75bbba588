// Search with V (the paper's appendix): a learner with a state value and no Q. V regresses by
// expectile on the one-step TD target r + gamma V_target(s') (expectile 0.5 is plain TD); the flow
// policy is trained by advantage-weighted regression (Peng et al. 2019) with the TD advantage
// A = r + gamma V_target(s') - V(s) and weights min(exp(A / beta), max_weight). Acts with one flow
// sample; under QWM the search scores its nodes with V (search::ValueCritic).

#include "models/flow_policy.h"
#include "models/module_utils.h"
#include "models/value_net.h"
#include "qwm/agent_base.h"
#include "qwm/baseline_losses.h"
#include "qwm/torchscript_export.h"

namespace qwm {
namespace {

class AWR : public detail::AgentBase {
 public:
  AWR(const RunConfig& config, int64_t state_dim, int64_t action_dim)
      : AgentBase(config, state_dim, action_dim, /*with_q_critic=*/false), awr_(config.awr) {
    flow_ = make_flow(config.flow);
    value_ = make_value_net(config.value);
    target_value_ = models::deep_copy(value_);
    for (auto& p : target_value_->parameters()) p.set_requires_grad(false);
    sampler_ = std::make_unique<search::FlowSampler>(flow_);
    value_critic_ = std::make_unique<search::ValueCritic>(value_);
    flow_optimizer_ = std::make_unique<torch::optim::Adam>(flow_->parameters(), torch::optim::AdamOptions(config.train.lr));
    value_optimizer_ = std::make_unique<torch::optim::Adam>(value_->parameters(), torch::optim::AdamOptions(config.train.lr));
  }

  std::string kind() const override { return "awr"; }

  torch::Tensor act(const torch::Tensor& obs, ActMode) override {
    c10::InferenceMode guard;
    return flow_->sample(obs.to(device_, torch::kFloat32), 1, generator_).squeeze(1);
  }

  torch::Tensor td_target(const Batch& minibatch) override {
    torch::NoGradGuard no_grad;
    const Batch b = on_device(minibatch);
    return bootstrap(b, target_value_->forward(b.next_obs));
  }

  std::pair<torch::Tensor, torch::Tensor> value_step(const Batch& b) override {
    const auto v = value_->forward(b.obs);
    const auto loss = expectile_loss(td_target(b) - v, awr_.expectile);
    value_optimizer_->zero_grad();
    loss.backward();
    value_optimizer_->step();
    models::polyak_update(*target_value_, *value_, train_.tau);
    return {loss.detach(), v.detach().mean()};
  }

  Metrics update_policy(const Batch& minibatch) override {
    const Batch b = on_device(minibatch);
    torch::Tensor weights;
    {
      torch::NoGradGuard no_grad;
      const auto advantage = td_target(b) - value_->forward(b.obs);
      weights = advantage_weights(advantage, awr_.beta, awr_.max_weight);
    }
    const auto flow_loss = flow_->bc_loss(b.obs, b.actions, generator_, weights);
    flow_optimizer_->zero_grad();
    flow_loss.backward();
    flow_optimizer_->step();
    return {{"flow_loss", flow_loss.item<double>()}, {"weight_mean", weights.mean().item<double>()}};
  }

  // V(obs) for every action, and no spread (one network).
  search::Critic::Estimate q_estimate(const torch::Tensor& obs, const torch::Tensor&) override {
    c10::InferenceMode guard;
    const auto v = value_->forward(obs.to(device_, torch::kFloat32));
    return {v, torch::zeros_like(v)};
  }

  search::ActionSampler& search_sampler() override { return *sampler_; }
  search::Critic& search_critic() override { return *value_critic_; }


  // act() as TorchScript: act_from_noise(obs [B, S], noise [B, A]) integrates the flow from that
  // noise; forward(obs) draws it with torch.randn.
  void export_policy(const std::string& path, const ExportMetadata& metadata) override {
    export_flow_policy("AwrPolicy", *flow_, path, metadata);
  }

 private:
  Parts own_parts() const override {
    return {{{"awr/flow", flow_.ptr().get()},
             {"awr/value", value_.ptr().get()},
             {"awr/target_value", target_value_.ptr().get()}},
            {{"awr/flow_optimizer", flow_optimizer_.get()},
             {"awr/value_optimizer", value_optimizer_.get()}}};
  }

  AwrConfig awr_;
  models::FlowPolicy flow_{nullptr};
  models::ValueNet value_{nullptr}, target_value_{nullptr};
  std::unique_ptr<torch::optim::Adam> flow_optimizer_, value_optimizer_;
  std::unique_ptr<search::FlowSampler> sampler_;
  std::unique_ptr<search::ValueCritic> value_critic_;
};

}  // namespace

std::unique_ptr<Agent> make_awr(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return std::make_unique<AWR>(config, state_dim, action_dim);
}

}  // namespace qwm
