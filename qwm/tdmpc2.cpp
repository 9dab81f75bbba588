// TD-MPC2 (Hansen et al. 2024; nicklashansen/tdmpc2 tdmpc2.py), docs/training.md "TD-MPC2": a
// latent world model (models/tdmpc2_model.h) learnt on windows of H consecutive real steps, and MPPI
// (search/mppi.h) over that model to act. One update on a window batch:
//   targets   z'_t = encode(s_{t+1}) (no gradient), y_t = r_t + gamma (1 - done_t) min of a random
//             pair of target Q heads at (z'_t, prior(z'_t))
//   rollout   z_0 = encode(s_0), z_{t+1} = next(z_t, a_t)
//   losses    sum_t rho^t [consistency |z_{t+1} - z'_t|^2, reward CE(r_t), value CE(y_t) of every head],
//             each averaged over the horizon (and the heads), weighted 20 / 0.1 / 0.1
//   prior     maximises rho^t-weighted (Q / running 5-95 % range + entropy_coef scaled entropy)
//             on the rollout's latents, the model frozen
// then the target Q heads move by Polyak averaging. Every update is one such step on its own window
// batch; train.utd of them per env step. With tdmpc2.padded_windows a window may run past its
// episode's end (ReplayBuffer::sample_padded_windows) and every loss leaves the padded steps out.
#include <fmt/format.h>

#include "models/module_utils.h"
#include "models/running_scale.h"
#include "models/tdmpc2_model.h"
#include "qwm/agent_base.h"
#include "search/adapters.h"
#include "search/mppi.h"

namespace qwm {
namespace {

class TdMpc2 : public detail::AgentBase {
 public:
  TdMpc2(const RunConfig& config, int64_t state_dim, int64_t action_dim)
      : AgentBase(config, state_dim, action_dim, /*with_q_critic=*/false), cfg_(config.tdmpc2), scale_(config.tdmpc2.tau) {
    auto options = cfg_.model;
    options.state_dim = state_dim;
    options.action_dim = action_dim;
    model_ = models::TdMpc2Model(options);
    model_->to(device_);
    model_step_parameters_ = model_->encoder_parameters();
    for (const auto& p : model_->model_parameters()) model_step_parameters_.push_back(p);
    std::vector<torch::optim::OptimizerParamGroup> groups;
    groups.emplace_back(model_->encoder_parameters(),
                        std::make_unique<torch::optim::AdamOptions>(train_.lr * cfg_.encoder_lr_scale));
    groups.emplace_back(model_->model_parameters(), std::make_unique<torch::optim::AdamOptions>(train_.lr));
    model_optimizer_ = std::make_unique<torch::optim::Adam>(std::move(groups), torch::optim::AdamOptions(train_.lr));
    prior_optimizer_ = std::make_unique<torch::optim::Adam>(model_->prior_parameters(),
                                                            torch::optim::AdamOptions(train_.lr).eps(1e-5));
    latent_prior_ = std::make_unique<search::TdMpc2Prior>(model_, /*observations=*/false);
    latent_critic_ = std::make_unique<search::TdMpc2Critic>(model_, /*observations=*/false, &generator_);
    observed_prior_ = std::make_unique<search::TdMpc2Prior>(model_, /*observations=*/true);
    observed_critic_ = std::make_unique<search::TdMpc2Critic>(model_, /*observations=*/true, &generator_);
    dynamics_ = std::make_unique<search::TdMpc2Dynamics>(model_);
    reward_ = std::make_unique<search::TdMpc2Reward>(model_);
    if (cfg_.plan) {
      search::SearchModels models;
      models.sampler = latent_prior_.get();
      models.world_model = dynamics_.get();
      models.critic = latent_critic_.get();
      models.reward = reward_.get();
      planner_ = std::make_unique<search::MppiPlanner>(cfg_.mppi, models, action_dim);
    }
  }

  std::string kind() const override { return "tdmpc2"; }

  torch::Tensor act(const torch::Tensor& obs, ActMode mode) override { return act_in_episodes(obs, mode, {}); }

  torch::Tensor act_in_episodes(const torch::Tensor& obs, ActMode mode, const std::vector<int64_t>& episodes) override {
    c10::InferenceMode guard;
    const auto z = model_->encode(obs.to(device_, torch::kFloat32));
    if (!planner_) {
      auto drawn = model_->prior(z, generator_);
      return mode == ActMode::Eval ? drawn.mean : drawn.actions;
    }
    search::PlanContext context;
    context.episodes = episodes;
    context.explore = mode == ActMode::Sample;
    return planner_->plan(search::State(z), generator_, context).action;
  }

  void reset_plans() override {
    if (planner_) planner_->reset();
  }

  Batch sample_updates(const ReplayBuffer& replay, int64_t batch_size, int64_t utd) override {
    std::vector<Batch> parts;
    for (int64_t i = 0; i < utd; ++i)
      parts.push_back(cfg_.padded_windows ? replay.sample_padded_windows(batch_size, cfg_.horizon, generator_)
                                          : replay.sample_windows(batch_size, cfg_.horizon, generator_));
    return Batch::cat(parts);
  }

  // `batch` holds utd window batches (each time-major, horizon x batch rows): one model step and
  // one prior step on each.
  Metrics update(const Batch& batch, int64_t utd) override {
    return update_on_windows(batch, utd, cfg_.horizon, [this](const Batch& windows) {
      auto [metrics, latents] = model_step(windows);
      for (auto& m : prior_step(latents, windows_of(windows).real)) metrics.push_back(m);
      return metrics;
    });
  }

  Metrics update_critic(const Batch& windows) override { return model_step(on_device(windows)).first; }

  Metrics update_policy(const Batch& windows) override {
    const Batch b = on_device(windows);
    torch::Tensor latents;
    {
      torch::NoGradGuard no_grad;
      latents = rollout(b);
    }
    return prior_step(latents, windows_of(b).real);
  }

  torch::Tensor td_target(const Batch& minibatch) override {
    torch::NoGradGuard no_grad;
    const Batch b = on_device(minibatch);
    return target_of(b.rewards, model_->encode(b.next_obs), b.terminals);
  }

  search::Critic::Estimate q_estimate(const torch::Tensor& obs, const torch::Tensor& actions) override {
    c10::InferenceMode guard;
    return observed_critic_->q_with_spread(search::State(obs.to(device_, torch::kFloat32)),
                                           actions.to(device_, torch::kFloat32));
  }

  search::ActionSampler& search_sampler() override { return *observed_prior_; }
  search::Critic& search_critic() override { return *observed_critic_; }

  void save(torch::serialize::OutputArchive& archive) const override {
    AgentBase::save(archive);
    archive.write("tdmpc2/q_scale", torch::tensor(scale_.value(), torch::kFloat64));
  }
  void load(torch::serialize::InputArchive& archive) override {
    AgentBase::load(archive);
    torch::Tensor value;
    archive.read("tdmpc2/q_scale", value);
    scale_.set_value(value.item<double>());
  }

  void export_policy(const std::string&, const ExportMetadata&) override {
    throw std::runtime_error(
        "qwm export: a tdmpc2 agent acts by MPPI over its latent model, which has no TorchScript export; "
        "deploy it with `qwm eval` (docs/training.md \"TD-MPC2\")");
  }

  double q_scale() const { return scale_.value(); }

 private:
  Parts own_parts() const override {
    return {{{"tdmpc2/model", model_.ptr().get()}},
            {{"tdmpc2/model_optimizer", model_optimizer_.get()}, {"tdmpc2/prior_optimizer", prior_optimizer_.get()}}};
  }

  // rho^t for t < length, [length].
  torch::Tensor step_weights(int64_t length) const {
    return torch::pow(cfg_.rho, torch::arange(length, torch::TensorOptions().dtype(torch::kFloat32).device(device_)));
  }

  // r + gamma (1 - done) min-pair target Q at (z', prior(z')), z' the encoded next observation: [...].
  torch::Tensor target_of(const torch::Tensor& rewards, const torch::Tensor& next_z, const torch::Tensor& terminals) {
    const auto next_actions = model_->prior(next_z, generator_).actions;
    return rewards + train_.gamma * (1.0 - terminals) *
                         model_->q_of_random_pair(next_z, next_actions, /*target=*/true, /*take_min=*/true, generator_);
  }

  struct Windows {
    torch::Tensor obs, actions, rewards, next_obs, terminals;  // [H, B, ...]
    torch::Tensor real;  // [H, B] 1 on a stored step, 0 on padding past the episode's end
  };
  Windows windows_of(const Batch& b) const {
    const int64_t H = cfg_.horizon, B = b.size() / H;
    const auto real = b.valid.defined() ? b.valid.view({H, B}).to(b.rewards.dtype()) : torch::ones({H, B}, b.rewards.options());
    return {b.obs.view({H, B, -1}), b.actions.view({H, B, -1}), b.rewards.view({H, B}), b.next_obs.view({H, B, -1}),
            b.terminals.view({H, B}), real};
  }

  // The latents z_0 .. z_H of the model's rollout along the windows' actions: [H + 1, B, L].
  torch::Tensor rollout(const Batch& b) {
    const auto w = windows_of(b);
    std::vector<torch::Tensor> zs{model_->encode(w.obs[0])};
    for (int64_t t = 0; t < cfg_.horizon; ++t) zs.push_back(model_->next(zs.back(), w.actions[t]));
    return torch::stack(zs);
  }

  // One gradient step of encoder, dynamics, reward and Q heads; returns the metrics and the
  // rollout's latents (detached) for the prior.
  std::pair<Metrics, torch::Tensor> model_step(const Batch& b) {
    const auto w = windows_of(b);
    const int64_t H = cfg_.horizon;
    torch::Tensor next_z, targets;
    {
      torch::NoGradGuard no_grad;
      next_z = model_->encode(w.next_obs);
      targets = target_of(w.rewards, next_z, w.terminals);  // [H, B]
    }
    const auto weights = step_weights(H);
    std::vector<torch::Tensor> zs{model_->encode(w.obs[0])};
    torch::Tensor consistency = torch::zeros({}, weights.options());
    for (int64_t t = 0; t < H; ++t) {
      zs.push_back(model_->next(zs.back(), w.actions[t]));
      consistency = consistency + ((zs.back() - next_z[t]).pow(2).mean(-1) * w.real[t]).mean() * weights[t];
    }
    consistency = consistency / H;
    const auto latents = torch::stack(zs);  // [H + 1, B, L]
    const auto starts = latents.slice(0, 0, H);
    const auto& two_hot = model_->two_hot();
    const auto reward_ce = two_hot.cross_entropy(model_->reward_logits(starts, w.actions), w.rewards);  // [H, B]
    const auto reward_loss = ((reward_ce * w.real).mean(1) * weights).sum() / H;
    const auto q_logits = model_->q_logits(starts, w.actions);  // [E, H, B, bins]
    const auto value_ce = two_hot.cross_entropy(q_logits, targets.unsqueeze(0).expand({q_logits.size(0), H, targets.size(1)}));
    const auto value_loss = ((value_ce * w.real).mean(2) * weights).sum() / (H * q_logits.size(0));
    const auto total = cfg_.consistency_coef * consistency + cfg_.reward_coef * reward_loss + cfg_.value_coef * value_loss;
    model_optimizer_->zero_grad();
    total.backward();
    const double grad_norm = torch::nn::utils::clip_grad_norm_(model_step_parameters_, cfg_.grad_clip);
    model_optimizer_->step();
    model_->update_target_q(cfg_.tau);
    Metrics metrics{{"consistency_loss", consistency.item<double>()},
                    {"reward_loss", reward_loss.item<double>()},
                    {"value_loss", value_loss.item<double>()},
                    {"total_loss", total.item<double>()},
                    {"grad_norm", grad_norm},
                    {"q_mean", two_hot.decode(q_logits.detach()).mean().item<double>()}};
    return {metrics, latents.detach()};
  }

  // One step of the prior on the rollout's latents [H + 1, B, L]: Q / scale plus the scaled entropy,
  // weighted rho^t; z_{t+1} counts only where window step t is real ([H, B]).
  Metrics prior_step(const torch::Tensor& latents, const torch::Tensor& real) {
    const auto drawn = model_->prior(latents, generator_);
    auto q = model_->q_of_random_pair(latents, drawn.actions, /*target=*/false, /*take_min=*/false, generator_);  // [T, B]
    scale_.update(q[0].detach());
    q = scale_(q);
    const auto counted = torch::cat({torch::ones({1, real.size(1)}, real.options()), real});  // [H + 1, B]
    const auto loss =
        (-((cfg_.entropy_coef * drawn.scaled_entropy + q) * counted).mean(1) * step_weights(latents.size(0))).mean();
    prior_optimizer_->zero_grad();
    loss.backward();
    torch::nn::utils::clip_grad_norm_(model_->prior_parameters(), cfg_.grad_clip);
    prior_optimizer_->step();
    // The Q heads were only evaluated: drop the gradient the prior's loss left on them.
    model_optimizer_->zero_grad();
    return {{"prior_loss", loss.item<double>()},
            {"prior_entropy", drawn.scaled_entropy.detach().mean().item<double>()},
            {"q_scale", scale_.value()}};
  }

  TdMpc2Config cfg_;
  models::RunningScale scale_;
  models::TdMpc2Model model_{nullptr};
  std::vector<torch::Tensor> model_step_parameters_;  // encoder and model: what model_step clips
  std::unique_ptr<torch::optim::Adam> model_optimizer_, prior_optimizer_;
  std::unique_ptr<search::TdMpc2Prior> latent_prior_, observed_prior_;
  std::unique_ptr<search::TdMpc2Critic> latent_critic_, observed_critic_;
  std::unique_ptr<search::TdMpc2Dynamics> dynamics_;
  std::unique_ptr<search::TdMpc2Reward> reward_;
  std::unique_ptr<search::MppiPlanner> planner_;
};

}  // namespace

std::unique_ptr<Agent> make_tdmpc2(const RunConfig& config, int64_t state_dim, int64_t action_dim) {
  return std::make_unique<TdMpc2>(config, state_dim, action_dim);
}

}  // namespace qwm
