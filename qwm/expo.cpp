// EXPO (Dong et al. 2025): an expressive flow base policy trained by behaviour cloning on the mixed
// batch (an EMA copy acts), a small edit policy trained like a SAC actor, and the on-the-fly (OTF)
// policy: N base samples plus their N edits, argmax of Q, for acting and for the TD target.
#include <fmt/format.h>

#include "models/edit_policy.h"
#include "models/flow_policy.h"
#include "qwm/agent_base.h"
#include "qwm/torchscript_export.h"

namespace qwm {
namespace {

class EXPO : public detail::AgentBase {
 public:
  EXPO(const RunConfig& config, int64_t state_dim, int64_t action_dim)
      : AgentBase(config, state_dim, action_dim), expo_(config.expo) {
    flow_ = make_flow(config.flow);
    flow_ema_ = flow_->clone_ema();
    flow_ema_->to(device_);
    auto edit_options = config.edit;
    edit_options.state_dim = state_dim;
    edit_options.action_dim = action_dim;
    edit_options.validate();
    edit_ = models::EditPolicy(edit_options);
    edit_->to(device_);
    act_critic_ = make_critic(expo_.act_critic);
    sampler_ = std::make_unique<search::ExpoSampler>(flow_ema_, edit_, expo_.proposal, search_critic_.get(),
                                                     expo_.otf_samples);
    flow_optimizer_ = std::make_unique<torch::optim::AdamW>(flow_->parameters(),
                                                            torch::optim::AdamWOptions(config.train.lr));
    edit_optimizer_ = std::make_unique<torch::optim::Adam>(edit_->parameters(),
                                                           torch::optim::AdamOptions(config.train.lr));
  }

  std::string kind() const override { return "expo"; }

  // OTF candidates of every state: n base samples of `flow` and their edits: [B, 2n, A].
  torch::Tensor otf_candidates(models::FlowPolicy& flow, const torch::Tensor& s, int64_t n, bool deterministic_edit) {
    const auto base = flow->sample(s, n, generator_);  // [B, n, A]
    const auto edited = deterministic_edit ? edit_->deterministic_edit(s, base) : edit_->edit(s, base, generator_).edited;
    return torch::cat({base, edited}, 1);
  }

  // EXPO's acting choice at s [B, S]: the best of the EMA flow's OTF candidates by expo.act_critic.
  torch::Tensor act(const torch::Tensor& obs, ActMode mode) override {
    c10::InferenceMode guard;
    const auto s = obs.to(device_, torch::kFloat32);
    const auto candidates = otf_candidates(flow_ema_, s, expo_.otf_samples, /*deterministic_edit=*/mode == ActMode::Eval);
    const int64_t batch = candidates.size(0), count = candidates.size(1);
    const auto q = act_critic_->q(search::State(s.repeat_interleave(count, 0)),
                                  candidates.reshape({batch * count, action_dim_}))
                       .reshape({batch, count});
    return candidates.index({torch::arange(batch, q.options().dtype(torch::kLong)), q.argmax(1)});
  }

  torch::Tensor td_target(const Batch& minibatch) override {
    torch::NoGradGuard no_grad;
    const Batch b = on_device(minibatch);
    // EXPO: the target's action is the OTF choice of the online flow, scored by a random target pair.
    const auto candidates = otf_candidates(flow_, b.next_obs, expo_.otf_samples, false);
    const int64_t batch = candidates.size(0), count = candidates.size(1);
    const auto q = target_critic_
                       ->min_of_random_subset(b.next_obs.repeat_interleave(count, 0),
                                              candidates.reshape({batch * count, action_dim_}), 2, generator_)
                       .reshape({batch, count});
    const auto next_q = std::get<0>(q.max(1));
    return bootstrap(b, next_q);
  }

  Metrics update_policy(const Batch& minibatch) override {
    const Batch b = on_device(minibatch);
    // Base policy: flow-matching behaviour cloning on the mixed batch; the EMA copy follows.
    const auto flow_loss = flow_->bc_loss(b.obs, b.actions, generator_);
    flow_optimizer_->zero_grad();
    flow_loss.backward();
    flow_optimizer_->step();
    models::ema_update(flow_ema_, flow_, expo_.ema_rate);
    // Edit policy: max mean-ensemble Q of the edited base action, with an entropy bonus.
    torch::Tensor base;
    {
      torch::NoGradGuard no_grad;
      base = flow_->sample(b.obs, 1, generator_).squeeze(1);
    }
    const auto drawn = edit_->edit(b.obs, base, generator_);
    torch::Tensor edit_loss;
    {
      const models::FrozenParameters critic_weights(*critic_);  // only the edit policy learns from Q here
      edit_loss = (temperature() * drawn.log_prob - critic_->mean(b.obs, drawn.edited)).mean();
      edit_optimizer_->zero_grad();
      edit_loss.backward();
    }
    edit_optimizer_->step();
    const auto entropy = temperature_step(drawn.log_prob);
    return {{"flow_loss", flow_loss.item<double>()},
            {"edit_loss", edit_loss.item<double>()},
            {"entropy", entropy.item<double>()},
            {"temperature", temperature().item<double>()}};
  }

  search::ActionSampler& search_sampler() override { return *sampler_; }


  // act(obs, Eval) as TorchScript: act_from_noise(obs [B, S], noise [B, n, A]) is the OTF policy of
  // the EMA flow, deterministic edits and the mean critic given the flow's noise; forward(obs)
  // draws that noise with torch.randn.
  void export_policy(const std::string& path, const ExportMetadata& metadata) override {
    TorchScriptWriter writer("ExpoPolicy");
    writer.add_flow_sampler("flow", *flow_ema_);
    writer.add_mlp("edit", edit_->trunk());
    writer.add_critic("act_critic", expo_.act_critic.target ? *target_critic_ : *critic_, exported_reduction());
    const auto& edit = edit_->options();
    const std::string edited = fmt::format("base + {:.17g} * torch.tanh(self.edit(torch.cat([s, base], -1)).narrow(-1, 0, {}))",
                                           edit.beta, action_dim_);
    writer.add_method(fmt::format(R"(def act_from_noise(self, obs: Tensor, noise: Tensor) -> Tensor:
    batch = obs.size(0)
    n = noise.size(1)
    base = self.flow(obs, noise)
    s = obs.unsqueeze(1).expand([batch, n, obs.size(1)])
    edited = {edited}
    candidates = torch.cat([base, edited], 1)
    q = self.act_critic(torch.repeat_interleave(obs, 2 * n, 0), candidates.reshape([batch * 2 * n, {A}])).reshape([batch, 2 * n])
    best = torch.argmax(q, 1)
    return candidates[torch.arange(batch, device=obs.device), best]

def forward(self, obs: Tensor) -> Tensor:
    noise = torch.randn([obs.size(0), {n}, {A}], dtype=obs.dtype, device=obs.device)
    return self.act_from_noise(obs, noise)
)", fmt::arg("edited", edit.clip_to_bounds ? "torch.clamp(" + edited + ", -1.0, 1.0)" : edited),
                                  fmt::arg("A", action_dim_), fmt::arg("n", expo_.otf_samples)));
    writer.save(path, metadata);
  }

 private:
  // expo.act_critic as TorchScript reduces it; the random pair and lcb are not exported.
  TorchScriptWriter::CriticReduction exported_reduction() const {
    using Kind = search::CriticReduction::Kind;
    if (expo_.act_critic.kind == Kind::Mean) return TorchScriptWriter::CriticReduction::Mean;
    if (expo_.act_critic.kind == Kind::Min) return TorchScriptWriter::CriticReduction::Min;
    throw std::invalid_argument(fmt::format("qwm export: expo.act_critic = {} is not exported (mean and min are, "
                                            "of either ensemble)", search::to_string(expo_.act_critic)));
  }

  Parts own_parts() const override {
    return {{{"expo/flow", flow_.ptr().get()},
             {"expo/flow_ema", flow_ema_.ptr().get()},
             {"expo/edit", edit_.ptr().get()}},
            {{"expo/flow_optimizer", flow_optimizer_.get()},
             {"expo/edit_optimizer", edit_optimizer_.get()}}};
  }

  ExpoConfig expo_;
  models::FlowPolicy flow_{nullptr}, flow_ema_{nullptr};
  models::EditPolicy edit_{nullptr};
  std::unique_ptr<torch::optim::AdamW> flow_optimizer_;
  std::unique_ptr<torch::optim::Adam> edit_optimizer_;
  std::unique_ptr<search::ExpoSampler> sampler_;
  std::unique_ptr<search::EnsembleCritic> act_critic_;  // expo.act_critic
};

}  // namespace

std::unique_ptr<Agent> make_expo(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return std::make_unique<EXPO>(config, state_dim, action_dim);
}

}  // namespace qwm
