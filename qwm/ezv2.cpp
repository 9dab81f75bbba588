// EfficientZero V2 for state inputs (Wang et al. 2024; Shengjiewang-Jason/EfficientZeroV2),
// docs/training.md "EfficientZero V2": a latent model (models/ezv2_model.h) learnt on windows of K
// real steps s_0 a_0 r_0 ... s_K (ReplayBuffer::sample_padded_windows: a window may run past its
// episode's end, where its terms are masked out), and its sampled Gumbel search
// (search/gumbel_search.h) to act and to make the policy's targets. One update:
//   target model   a copy of the model, refreshed every target_every updates
//   value targets  G_K = V_target(s_K), G_p = r_p + gamma (1 - done_p) G_{p+1}: the n-step return to
//                  the window's end (n = K - p), cut at the episode's end
//   reanalysis     the target model's search at s_0 .. s_K, without noise: its chosen actions a*_p and,
//                  for one action dimension, the improved policy pi' over its arms
//   rollout        z_0 = represent(s_0), z_{k+1} = next(z_k, a_k), the gradient into each z_{k+1} halved
//   losses         value CE(G_p) at z_p (p < K); reward CE(r_k) at z_{k+1}; policy -log pi(a*_p | z_p)
//                  (one action dimension: -sum_j pi'_j log pi(a_j | z_p)) minus entropy_coef times its
//                  entropy (p <= K); consistency -cos(predict(project(z_k)), project(represent(s_k)))
//                  with the second side detached (k >= 1); each summed over its steps, all over K
// One Adam step (L2 weight decay, linear warm-up, clipped gradient norm) per window batch, train.utd
// of them per env step.
#include <fmt/format.h>

#include "models/module_utils.h"
#include "qwm/agent_base.h"
#include "search/adapters.h"
#include "search/gumbel_search.h"

namespace qwm {
namespace {

// The four search ingredients over one model's latent states.
struct LatentSearch {
  explicit LatentSearch(const models::EzV2Model& model, double discount)
      : sampler(model, /*observations=*/false), dynamics(model), critic(model, /*observations=*/false, discount),
        reward(model) {}
  search::SearchModels models() {
    search::SearchModels m;
    m.sampler = &sampler;
    m.world_model = &dynamics;
    m.critic = &critic;
    m.reward = &reward;
    return m;
  }
  search::EzV2Sampler sampler;
  search::EzV2Dynamics dynamics;
  search::EzV2Critic critic;
  search::EzV2Reward reward;
};

class EzV2 : public detail::AgentBase {
 public:
  EzV2(const RunConfig& config, int64_t state_dim, int64_t action_dim)
      : AgentBase(config, state_dim, action_dim, /*with_q_critic=*/false), cfg_(config.ezv2) {
    auto options = cfg_.model;
    options.state_dim = state_dim;
    options.action_dim = action_dim;
    model_ = models::EzV2Model(options);
    model_->to(device_);
    target_ = models::deep_copy(model_);
    models::set_requires_grad(*target_, false);
    optimizer_ = std::make_unique<torch::optim::Adam>(model_->parameters(),
                                                      torch::optim::AdamOptions(train_.lr).weight_decay(cfg_.weight_decay));
    observed_sampler_ = std::make_unique<search::EzV2Sampler>(model_, /*observations=*/true);
    observed_critic_ = std::make_unique<search::EzV2Critic>(model_, /*observations=*/true, train_.gamma);
    online_ = std::make_unique<LatentSearch>(model_, train_.gamma);
    targets_ = std::make_unique<LatentSearch>(target_, train_.gamma);
    auto gumbel = cfg_.gumbel;
    gumbel.discount = train_.gamma;
    collect_planner_ = std::make_unique<search::GumbelPlanner>(gumbel, online_->models());
    reanalyse_planner_ = std::make_unique<search::GumbelPlanner>(gumbel, targets_->models());
    auto policy_only = gumbel;  // EZ-V2 evaluates without the widened arms
    policy_only.policy_samples = policy_only.root_samples;
    eval_planner_ = std::make_unique<search::GumbelPlanner>(policy_only, online_->models());
  }

  std::string kind() const override { return "ezv2"; }

  torch::Tensor act(const torch::Tensor& obs, ActMode mode) override {
    c10::InferenceMode guard;
    const auto z = model_->represent(obs.to(device_, torch::kFloat32));
    if (!cfg_.plan) {
      const auto policy = model_->policy(z);
      return mode == ActMode::Eval ? torch::tanh(policy.mean) : policy.sample(1, generator_).select(-2, 0);
    }
    search::PlanContext context;
    context.explore = mode == ActMode::Sample;
    auto& planner = mode == ActMode::Eval ? *eval_planner_ : *collect_planner_;
    return planner.plan(search::State(z), generator_, context).action;
  }

  Batch sample_updates(const ReplayBuffer& replay, int64_t batch_size, int64_t utd) override {
    std::vector<Batch> parts;
    for (int64_t i = 0; i < utd; ++i) parts.push_back(replay.sample_padded_windows(batch_size, cfg_.unroll, generator_));
    return Batch::cat(parts);
  }

  Metrics update(const Batch& batch, int64_t utd) override {
    return update_on_windows(batch, utd, cfg_.unroll, [this](const Batch& windows) { return learn_step(windows); });
  }

  // The value, reward, policy and consistency terms are one loss: both halves are that one step.
  Metrics update_critic(const Batch& windows) override { return learn_step(on_device(windows)); }
  Metrics update_policy(const Batch& windows) override { return learn_step(on_device(windows)); }

  // r + gamma (1 - terminal) V_target(represent_target(s')): the one-step form of the value targets.
  torch::Tensor td_target(const Batch& minibatch) override {
    torch::NoGradGuard no_grad;
    const Batch b = on_device(minibatch);
    return bootstrap(b, target_->value(target_->represent(b.next_obs)));
  }

  search::Critic::Estimate q_estimate(const torch::Tensor& obs, const torch::Tensor& actions) override {
    c10::InferenceMode guard;
    const auto q = observed_critic_->q(search::State(obs.to(device_, torch::kFloat32)), actions.to(device_, torch::kFloat32));
    return {q, torch::zeros_like(q)};  // one value head: no spread
  }

  search::ActionSampler& search_sampler() override { return *observed_sampler_; }
  search::Critic& search_critic() override { return *observed_critic_; }

  void save(torch::serialize::OutputArchive& archive) const override {
    AgentBase::save(archive);
    archive.write("ezv2/updates", torch::tensor(updates_, torch::kLong));
  }
  void load(torch::serialize::InputArchive& archive) override {
    AgentBase::load(archive);
    torch::Tensor value;
    archive.read("ezv2/updates", value);
    updates_ = value.item<int64_t>();
  }

  void export_policy(const std::string&, const ExportMetadata&) override {
    throw std::runtime_error(
        "qwm export: an ezv2 agent acts by the Gumbel search over its latent model, which has no TorchScript export; "
        "deploy it with `qwm eval` (docs/training.md \"EfficientZero V2\")");
  }

 private:
  Parts own_parts() const override {
    return {{{"ezv2/model", model_.ptr().get()}, {"ezv2/target", target_.ptr().get()}},
            {{"ezv2/optimizer", optimizer_.get()}}};
  }

  struct Targets {
    torch::Tensor values;       // [K, B]: G_p
    torch::Tensor best;         // [K + 1, B, A]: the reanalysed search's actions
    torch::Tensor arms;         // [K + 1, B, m, A] and
    torch::Tensor improved;     // [K + 1, B, m]: pi' over them (one action dimension only)
    torch::Tensor consistency;  // [K, B, L]: project(represent(s_k)), k >= 1
  };

  // Everything the loss compares against, without gradient. observations [K + 1, B, S] (s_0 .. s_K),
  // valid [K, B] (step p is real, not padding past the episode's end).
  Targets targets_of(const torch::Tensor& observations, const torch::Tensor& rewards, const torch::Tensor& terminals,
                     const torch::Tensor& valid) {
    const int64_t K = cfg_.unroll, B = observations.size(1);
    torch::NoGradGuard no_grad;
    Targets out;
    const auto latents = target_->represent(observations);
    const auto values = target_->value(latents);  // [K + 1, B]
    // G_K = V(s_K); a real step p backs up r_p + gamma (1 - done_p) G_{p+1}; past the episode's end
    // the return is cut at V(s_p), the bootstrap at its last stored step.
    std::vector<torch::Tensor> returns(static_cast<size_t>(K));
    auto G = values[K];
    for (int64_t p = K - 1; p >= 0; --p) {
      G = torch::where(valid[p], rewards[p] + train_.gamma * (1.0 - terminals[p]) * G, values[p]);
      returns[static_cast<size_t>(p)] = G;
    }
    out.values = torch::stack(returns);
    search::PlanContext context;  // no exploration noise
    const auto searched = reanalyse_planner_->plan(search::State(latents.reshape({(K + 1) * B, -1})), generator_, context);
    // The search ran under InferenceMode: clones are ordinary tensors that autograd may save.
    out.best = searched.action.clone().view({K + 1, B, action_dim_});
    if (action_dim_ == 1) {
      const auto m = searched.candidates.size(1);
      out.arms = searched.candidates.clone().view({K + 1, B, m, action_dim_});
      out.improved = search::improved_policy(searched.q, searched.visits, cfg_.gumbel.c_visit, cfg_.gumbel.c_scale)
                         .clone()
                         .view({K + 1, B, m});
    }
    out.consistency = model_->project(model_->represent(observations.slice(0, 1)));
    return out;
  }

  Metrics learn_step(const Batch& b) {
    const int64_t K = cfg_.unroll, B = b.size() / K;
    const auto obs = b.obs.view({K, B, -1}), actions = b.actions.view({K, B, -1});
    const auto rewards = b.rewards.view({K, B}), terminals = b.terminals.view({K, B});
    const auto valid = b.valid.defined() ? b.valid.view({K, B}) : torch::ones({K, B}, rewards.options().dtype(torch::kBool));
    // s_0, then each step's own next observation: real up to the step after the episode's last.
    const auto observations = torch::cat({obs.narrow(0, 0, 1), b.next_obs.view({K, B, -1})});  // [K + 1, B, S]
    const auto targets = targets_of(observations, rewards, terminals, valid);
    // A step's terms count where it is real, and z_p's (p >= 1) where the step into it is, so the
    // last transition's reward is learnt, which EZ-V2's mask drops (docs/training.md, EfficientZero V2).
    const auto step_mask = valid.to(rewards.dtype());                                          // [K, B]
    const auto state_mask = torch::cat({torch::ones({1, B}, step_mask.options()), step_mask});  // [K + 1, B]

    std::vector<torch::Tensor> zs{model_->represent(obs[0])};
    for (int64_t k = 0; k < K; ++k) {
      const auto next = model_->next(zs.back(), actions[k]);
      zs.push_back(0.5 * next + 0.5 * next.detach());  // EZ-V2 halves the gradient into every unrolled state
    }
    const auto latents = torch::stack(zs);  // [K + 1, B, L]
    const auto& two_hot = model_->two_hot();
    const auto value_logits = model_->value_logits(latents.slice(0, 0, K));
    const auto value_loss = (two_hot.cross_entropy(value_logits, targets.values) * step_mask).mean(1).sum();
    const auto reward_loss =
        (two_hot.cross_entropy(model_->reward_logits(latents.slice(0, 1)), rewards) * step_mask).mean(1).sum();
    const auto policy = model_->policy(latents);
    const auto policy_nll = action_dim_ == 1
                                ? -(targets.improved * policy.log_prob(targets.arms)).sum(-1)
                                : -policy.log_prob(targets.best.unsqueeze(-2)).squeeze(-1);  // [K + 1, B]
    const auto policy_loss = (policy_nll * state_mask).mean(1).sum();
    const auto entropy = (-policy.log_prob(policy.sample(1, generator_)).squeeze(-1) * state_mask).mean(1).sum();
    const auto predicted = model_->predict(model_->project(latents.slice(0, 1)));
    const auto consistency =
        (-torch::cosine_similarity(predicted, targets.consistency, -1) * state_mask.slice(0, 1)).mean(1).sum();
    const auto total = (cfg_.value_coef * value_loss + cfg_.reward_coef * reward_loss + cfg_.policy_coef * policy_loss +
                        cfg_.consistency_coef * consistency - cfg_.entropy_coef * entropy) /
                       static_cast<double>(K);

    const double lr = train_.lr * (cfg_.warmup > 0 ? std::min(1.0, static_cast<double>(updates_ + 1) / cfg_.warmup) : 1.0);
    for (auto& group : optimizer_->param_groups()) static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
    optimizer_->zero_grad();
    total.backward();
    const double grad_norm = torch::nn::utils::clip_grad_norm_(model_->parameters(), cfg_.grad_clip);
    optimizer_->step();
    if (++updates_ % cfg_.target_every == 0) models::polyak_update(*target_, *model_, 1.0);

    const double K1 = static_cast<double>(K + 1);
    return {{"value_loss", value_loss.item<double>() / K},
            {"reward_loss", reward_loss.item<double>() / K},
            {"policy_loss", policy_loss.item<double>() / K1},
            {"consistency_loss", consistency.item<double>() / K},
            {"entropy", entropy.item<double>() / K1},
            {"total_loss", total.item<double>()},
            {"grad_norm", grad_norm},
            {"v_mean", two_hot.decode(value_logits[0].detach()).mean().item<double>()},
            {"lr", lr}};
  }

  EzV2Config cfg_;
  models::EzV2Model model_{nullptr}, target_{nullptr};
  std::unique_ptr<torch::optim::Adam> optimizer_;
  std::unique_ptr<search::EzV2Sampler> observed_sampler_;
  std::unique_ptr<search::EzV2Critic> observed_critic_;
  std::unique_ptr<LatentSearch> online_, targets_;
  std::unique_ptr<search::GumbelPlanner> collect_planner_, eval_planner_, reanalyse_planner_;
  int64_t updates_ = 0;
};

}  // namespace

std::unique_ptr<Agent> make_ezv2(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return std::make_unique<EzV2>(config, state_dim, action_dim);
}

}  // namespace qwm
