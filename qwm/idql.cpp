// IDQL, flow variant (Hansen-Estruch et al. 2023; IFQL in seohongpark/fql and ColinQiyangLi/qam):
// V by expectile regression on the target critics' min-pair Q of the data's actions, the critic
// towards r + gamma V(s') (no policy in the target), a flow policy trained by behaviour cloning
// only, and acting by best-of-N: N flow samples, the one with the highest min-over-ensemble Q.
#include <fmt/format.h>

#include "models/flow_policy.h"
#include "models/value_net.h"
#include "qwm/agent_base.h"
#include "qwm/baseline_losses.h"
#include "qwm/torchscript_export.h"

namespace qwm {
namespace {

class IDQL : public detail::AgentBase {
 public:
  IDQL(const RunConfig& config, int64_t state_dim, int64_t action_dim)
      : AgentBase(config, state_dim, action_dim), idql_(config.idql) {
    flow_ = make_flow(config.flow);
    value_ = make_value_net(config.value);
    sampler_ = std::make_unique<search::FlowSampler>(flow_);
    flow_optimizer_ = std::make_unique<torch::optim::Adam>(flow_->parameters(), torch::optim::AdamOptions(config.train.lr));
    value_optimizer_ = std::make_unique<torch::optim::Adam>(value_->parameters(), torch::optim::AdamOptions(config.train.lr));
  }

  std::string kind() const override { return "idql"; }

  // Best-of-N in both modes (IDQL has no deterministic policy): the flow's N samples, argmax of
  // the min over the ensemble.
  torch::Tensor act(const torch::Tensor& obs, ActMode) override {
    c10::InferenceMode guard;
    const auto s = obs.to(device_, torch::kFloat32);
    const int64_t batch = s.size(0), n = idql_.samples;
    const auto candidates = flow_->sample(s, n, generator_);  // [B, N, A]
    const auto q = std::get<0>(critic_->forward(s.repeat_interleave(n, 0), candidates.reshape({batch * n, action_dim_}))
                                   .min(0))
                       .reshape({batch, n});
    return candidates.index({torch::arange(batch, q.options().dtype(torch::kLong)), q.argmax(1)});
  }

  torch::Tensor td_target(const Batch& minibatch) override {
    torch::NoGradGuard no_grad;
    const Batch b = on_device(minibatch);
    return bootstrap(b, value_->forward(b.next_obs));
  }

  // V's expectile step on min-pair Q_target(s, a) of the data's actions, then the critic's step
  // towards r + gamma V(s') with the updated V (as one joint step of the reference code does).
  std::pair<torch::Tensor, torch::Tensor> value_step(const Batch& b) override {
    torch::Tensor q_data;
    {
      torch::NoGradGuard no_grad;
      q_data = target_critic_->min_of_random_subset(b.obs, b.actions, 2, generator_);
    }
    const auto value_loss = expectile_loss(q_data - value_->forward(b.obs), idql_.expectile);
    value_optimizer_->zero_grad();
    value_loss.backward();
    value_optimizer_->step();
    return critic_step(b, td_target(b));
  }

  Metrics update_policy(const Batch& minibatch) override {
    const Batch b = on_device(minibatch);
    const auto flow_loss = flow_->bc_loss(b.obs, b.actions, generator_);
    flow_optimizer_->zero_grad();
    flow_loss.backward();
    flow_optimizer_->step();
    torch::Tensor v;
    {
      torch::NoGradGuard no_grad;
      v = value_->forward(b.obs).mean();
    }
    return {{"flow_loss", flow_loss.item<double>()}, {"v_mean", v.item<double>()}};
  }

  search::ActionSampler& search_sampler() override { return *sampler_; }


  // act() as TorchScript: act_from_noise(obs [B, S], noise [B, N, A]) ranks the flow's samples of
  // that noise by the ensemble's min; forward(obs) draws the noise with torch.randn.
  void export_policy(const std::string& path, const ExportMetadata& metadata) override {
    TorchScriptWriter writer("IdqlPolicy");
    writer.add_flow_sampler("flow", *flow_);
    writer.add_critic("act_critic", *critic_, TorchScriptWriter::CriticReduction::Min);
    writer.add_method(fmt::format(R"(def act_from_noise(self, obs: Tensor, noise: Tensor) -> Tensor:
    batch = obs.size(0)
    n = noise.size(1)
    candidates = self.flow(obs, noise)
    q = self.act_critic(torch.repeat_interleave(obs, n, 0), candidates.reshape([batch * n, {A}])).reshape([batch, n])
    best = torch.argmax(q, 1)
    return candidates[torch.arange(batch, device=obs.device), best]

def forward(self, obs: Tensor) -> Tensor:
    noise = torch.randn([obs.size(0), {n}, {A}], dtype=obs.dtype, device=obs.device)
    return self.act_from_noise(obs, noise)
)", fmt::arg("A", action_dim_), fmt::arg("n", idql_.samples)));
    writer.save(path, metadata);
  }

 private:
  Parts own_parts() const override {
    return {{{"idql/flow", flow_.ptr().get()},
             {"idql/value", value_.ptr().get()}},
            {{"idql/flow_optimizer", flow_optimizer_.get()},
             {"idql/value_optimizer", value_optimizer_.get()}}};
  }

  IdqlConfig idql_;
  models::FlowPolicy flow_{nullptr};
  models::ValueNet value_{nullptr};
  std::unique_ptr<torch::optim::Adam> flow_optimizer_, value_optimizer_;
  std::unique_ptr<search::FlowSampler> sampler_;
};

}  // namespace

std::unique_ptr<Agent> make_idql(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return std::make_unique<IDQL>(config, state_dim, action_dim);
}

}  // namespace qwm
