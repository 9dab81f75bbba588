#pragma once
// Shared pieces of the agents (internal to qwm/): device and generator, the critic ensemble with
// its target, the SAC temperature, archive helpers. Includes torch: only for qwm/*.cpp.
#include <torch/torch.h>

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "models/critic_ensemble.h"
#include "models/critic_trainer.h"
#include "models/flow_policy.h"
#include "models/value_net.h"
#include "qwm/agent.h"
#include "qwm/run_config.h"
#include "search/adapters.h"

namespace qwm::detail {

class AgentBase : public Agent {
 public:
  // with_q_critic = false: an agent without Q (awr); critic_, its target, critic_trainer_ and
  // search_critic_ stay empty and the agent supplies its own update, q_estimate and search critic.
  AgentBase(const RunConfig& config, int64_t state_dim, int64_t action_dim, bool with_q_critic = true);

  const torch::Device& device() const override { return device_; }
  at::Generator& generator() override { return generator_; }
  search::Critic& search_critic() override { return *search_critic_; }
  std::vector<torch::Tensor> network_tensors() override;
  // The shared state (kind, dims, critics, temperature, generator), then own_parts().
  void save(torch::serialize::OutputArchive& archive) const override;
  void load(torch::serialize::InputArchive& archive) override;
  search::Critic::Estimate q_estimate(const torch::Tensor& obs, const torch::Tensor& actions) override;
  Metrics update(const Batch& batch, int64_t utd) override;
  // One step of the agent's value learning (value_step): the Q ensemble towards td_target.
  Metrics update_critic(const Batch& minibatch) override {
    auto [loss, q] = value_step(on_device(minibatch));
    return {{"critic_loss", loss.item<double>()}, {"q_mean", q.item<double>()}};
  }
  // For tests and diagnostics.
  models::CriticEnsemble& critic_network() { return critic_; }
  models::CriticEnsemble& target_critic_network() { return target_critic_; }
  double temperature_value() const { return log_temperature_.exp().item<double>(); }

 protected:
  // What one of the `utd` updates of an env step learns, on a minibatch on the device: by default
  // one critic step towards td_target. Returns the loss and the mean value (detached scalars).
  virtual std::pair<torch::Tensor, torch::Tensor> value_step(const Batch& minibatch) {
    return critic_step(minibatch, td_target(minibatch));
  }
  // One critic step towards `target` ([B], no gradient) on `minibatch`, then the Polyak update
  // (models::CriticTrainer). Returns the loss and the mean Q, both detached scalars.
  std::pair<torch::Tensor, torch::Tensor> critic_step(const Batch& minibatch, const torch::Tensor& target);
  // The SAC temperature step on the policy's log-probabilities (detached inside).
  torch::Tensor temperature_step(const torch::Tensor& log_prob);
  torch::Tensor temperature() const { return log_temperature_.exp().detach(); }
  Batch on_device(const Batch& batch) const { return batch.to(device_); }
  // update() of the agents that learn from windows (tdmpc2, ezv2): `batch` holds utd batches of
  // windows of `length` steps, time-major; `step` learns from each on the device, and the metrics
  // are averaged over them.
  Metrics update_on_windows(const Batch& batch, int64_t utd, int64_t length,
                            const std::function<Metrics(const Batch&)>& step) const;
  // The TD target r + gamma (1 - terminal) next_value of a minibatch: a success terminal stops the
  // bootstrap, a horizon truncation does not (it is not a terminal in the replay).
  torch::Tensor bootstrap(const Batch& b, const torch::Tensor& next_value) const {
    return b.rewards + train_.gamma * (1.0 - b.terminals) * next_value;
  }
  // bootstrap from the min of a random pair of target critics at next_actions [B, A] (no gradient):
  // the core's TD target for the agents that learn Q with a policy action.
  torch::Tensor bootstrap_min_pair(const Batch& b, const torch::Tensor& next_actions) {
    return bootstrap(b, target_critic_->min_of_random_subset(b.next_obs, next_actions, 2, generator_));
  }
  // Networks of the configured sizes for this agent's dims, on its device (throw on bad options).
  models::FlowPolicy make_flow(models::FlowPolicyOptions options) const;
  models::ValueNet make_value_net(models::ValueNetOptions options) const;
  // The critic ensemble (online or target) reduced by `reduction`, as the search and acting read it.
  std::unique_ptr<search::EnsembleCritic> make_critic(const search::CriticReduction& reduction);
  // The agent's networks beyond the critic and its target, and its optimisers, each under its
  // checkpoint key: network_tensors(), save() and load() walk these lists.
  struct Parts {
    std::vector<std::pair<std::string, torch::nn::Module*>> networks;
    std::vector<std::pair<std::string, torch::optim::Optimizer*>> optimizers;
  };
  virtual Parts own_parts() const = 0;

  TrainConfig train_;
  int64_t state_dim_, action_dim_;
  torch::Device device_;
  at::Generator generator_;
  double target_entropy_;
  models::CriticEnsemble critic_{nullptr}, target_critic_{nullptr};
  torch::Tensor log_temperature_;
  std::unique_ptr<models::CriticTrainer> critic_trainer_;  // critic_'s Adam and the target's Polyak
  std::unique_ptr<torch::optim::Adam> temperature_optimizer_;
  std::unique_ptr<search::EnsembleCritic> search_critic_;  // search.critic over critic_
};

// Sub-archive helpers.
void write_module(torch::serialize::OutputArchive& archive, const std::string& key, const torch::nn::Module& module);
void read_module(torch::serialize::InputArchive& archive, const std::string& key, torch::nn::Module& module);
template <class Optimizer>
void write_optimizer(torch::serialize::OutputArchive& archive, const std::string& key, const Optimizer& optimizer) {
  torch::serialize::OutputArchive sub;
  optimizer.save(sub);
  archive.write(key, sub);
}
template <class Optimizer>
void read_optimizer(torch::serialize::InputArchive& archive, const std::string& key, Optimizer& optimizer) {
  torch::serialize::InputArchive sub;
  archive.read(key, sub);
  optimizer.load(sub);
}

}  // namespace qwm::detail
