// FQL (Park et al. 2025; seohongpark/fql agents/fql.py): a flow policy trained by behaviour cloning
// only, and a one-step policy mu([s, z]) that acts. mu minimises
//   alpha |mu(s, z) - flow(s, z)|^2 - Q(s, clip(mu(s, z)))
// (the flow's Euler integration of the same noise z as the distillation target, the mean of the
// ensemble as Q, optionally divided by mean |Q|); the TD target's action is clip(mu(s', z')).
#include <fmt/format.h>

#include "models/flow_policy.h"
#include "models/mlp.h"
#include "models/random.h"
#include "qwm/agent_base.h"
#include "qwm/baseline_losses.h"
#include "qwm/torchscript_export.h"

namespace qwm {
namespace {

class FQL : public detail::AgentBase {
 public:
  FQL(const RunConfig& config, int64_t state_dim, int64_t action_dim)
      : AgentBase(config, state_dim, action_dim), fql_(config.fql) {
    flow_ = make_flow(config.flow);
    auto policy_options = config.fql.policy;
    policy_options.input_dim = state_dim + action_dim;
    policy_options.output_dim = action_dim;
    policy_options.validate();
    policy_ = models::MLP(policy_options);
    policy_->to(device_);
    sampler_ = std::make_unique<search::OneStepPolicySampler>(policy_);
    flow_optimizer_ = std::make_unique<torch::optim::Adam>(flow_->parameters(), torch::optim::AdamOptions(config.train.lr));
    policy_optimizer_ = std::make_unique<torch::optim::Adam>(policy_->parameters(), torch::optim::AdamOptions(config.train.lr));
  }

  std::string kind() const override { return "fql"; }

  // One draw of the one-step policy in both modes (FQL evaluates with fresh noise as well).
  torch::Tensor act(const torch::Tensor& obs, ActMode) override {
    c10::InferenceMode guard;
    return one_step(obs.to(device_, torch::kFloat32), noise_like(obs.size(0))).clamp(-1.0, 1.0);
  }

  torch::Tensor td_target(const Batch& minibatch) override {
    torch::NoGradGuard no_grad;
    const Batch b = on_device(minibatch);
    const auto next_actions = one_step(b.next_obs, noise_like(b.size())).clamp(-1.0, 1.0);
    return bootstrap_min_pair(b, next_actions);
  }

  Metrics update_policy(const Batch& minibatch) override {
    const Batch b = on_device(minibatch);
    const auto flow_loss = flow_->bc_loss(b.obs, b.actions, generator_);
    flow_optimizer_->zero_grad();
    flow_loss.backward();
    flow_optimizer_->step();

    const auto z = noise_like(b.size());
    torch::Tensor flow_actions;
    {
      torch::NoGradGuard no_grad;
      flow_actions = flow_->sample_from_noise(b.obs, z.unsqueeze(1)).squeeze(1);
    }
    const auto actions = one_step(b.obs, z);
    const models::FrozenParameters critic_weights(*critic_);  // only the one-step policy learns from Q here
    const auto loss = fql_policy_loss(actions, flow_actions, critic_->mean(b.obs, actions.clamp(-1.0, 1.0)),
                                      fql_.alpha, fql_.normalize_q);
    policy_optimizer_->zero_grad();
    loss.total.backward();
    policy_optimizer_->step();
    return {{"flow_loss", flow_loss.item<double>()},
            {"distill_loss", loss.distill.item<double>()},
            {"q_loss", loss.q_term.item<double>()}};
  }

  search::ActionSampler& search_sampler() override { return *sampler_; }


  // act() as TorchScript: act_from_noise(obs [B, S], noise [B, A]) = clip(mu([obs, noise])),
  // forward(obs) draws the noise with torch.randn.
  void export_policy(const std::string& path, const ExportMetadata& metadata) override {
    TorchScriptWriter writer("FqlPolicy");
    writer.add_mlp("policy", *policy_);
    writer.add_method(fmt::format(R"(def act_from_noise(self, obs: Tensor, noise: Tensor) -> Tensor:
    return torch.clamp(self.policy(torch.cat([obs, noise], -1)), -1.0, 1.0)

def forward(self, obs: Tensor) -> Tensor:
    noise = torch.randn([obs.size(0), {}], dtype=obs.dtype, device=obs.device)
    return self.act_from_noise(obs, noise)
)", action_dim_));
    writer.save(path, metadata);
  }

 private:
  Parts own_parts() const override {
    return {{{"fql/flow", flow_.ptr().get()},
             {"fql/policy", policy_.ptr().get()}},
            {{"fql/flow_optimizer", flow_optimizer_.get()},
             {"fql/policy_optimizer", policy_optimizer_.get()}}};
  }

  torch::Tensor noise_like(int64_t rows) {
    return models::standard_normal({rows, action_dim_}, torch::TensorOptions().device(device_), generator_);
  }
  torch::Tensor one_step(const torch::Tensor& s, const torch::Tensor& z) { return policy_->forward(torch::cat({s, z}, 1)); }

  FqlConfig fql_;
  models::FlowPolicy flow_{nullptr};
  models::MLP policy_{nullptr};
  std::unique_ptr<torch::optim::Adam> flow_optimizer_, policy_optimizer_;
  std::unique_ptr<search::OneStepPolicySampler> sampler_;
};

}  // namespace

std::unique_ptr<Agent> make_fql(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return std::make_unique<FQL>(config, state_dim, action_dim);
}

}  // namespace qwm
