#pragma once
// Learners (docs/training.md): an Agent acts on batched observations, learns from replay
// batches, and exposes the two ingredients the world-model search needs from it: a policy sampler
// and a critic. QWM (qwm/qwm_policy.h) wraps any Agent with a frozen world model and TreeSearch.
//
//   auto agent = qwm::make_agent(config, state_dim, action_dim);
//   auto actions = agent->act(obs, qwm::ActMode::Sample);        // obs [B, S] -> [B, A]
//   auto metrics = agent->update(replay.sample(256, 20, gen), 20);  // 20 critic updates + 1 actor
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "qwm/replay.h"
#include "search/interfaces.h"

namespace torch::serialize {
class OutputArchive;
class InputArchive;
}  // namespace torch::serialize

namespace qwm {

struct RunConfig;
struct ExportMetadata;

// Sample: the exploring behaviour policy (online data collection). Eval: the deterministic or
// greedy policy used for evaluation.
enum class ActMode { Sample, Eval };

// Named scalars of one update, in a fixed order per agent.
using Metrics = std::vector<std::pair<std::string, double>>;

class Agent {
 public:
  virtual ~Agent() = default;
  virtual std::string kind() const = 0;  // the config's agent: one of agent_kinds() (qwm/run_config.h)

  // obs [B, S] (any device/dtype) -> actions [B, A] in [-1, 1] on the agent's device.
  virtual torch::Tensor act(const torch::Tensor& obs, ActMode mode) = 0;
  // act() for rows of running episodes (one id per row, or empty: none continues): an agent that
  // plans (tdmpc2) carries its plan from step to step of an episode; the others ignore the ids.
  virtual torch::Tensor act_in_episodes(const torch::Tensor& obs, ActMode mode, const std::vector<int64_t>& episodes) {
    (void)episodes;
    return act(obs, mode);
  }
  // Forgets what act_in_episodes kept (an evaluation starts or ends).
  virtual void reset_plans() {}

  // What one env step's update() learns from: `utd` minibatches of `batch_size` transitions; for
  // tdmpc2 and ezv2, `utd` batches of windows of steps (ReplayBuffer::sample_windows and
  // sample_padded_windows).
  virtual Batch sample_updates(const ReplayBuffer& replay, int64_t batch_size, int64_t utd) {
    return replay.sample(batch_size, utd, generator());
  }

  // The learning of one env step: `batch` holds `utd` consecutive minibatches of equal size; one
  // critic update (with a Polyak target update; idql also steps V, awr only V) on each, then one
  // policy / temperature update on the last minibatch.
  virtual Metrics update(const Batch& batch, int64_t utd) = 0;
  // The two halves, for tests and benchmarks.
  virtual Metrics update_critic(const Batch& minibatch) = 0;
  virtual Metrics update_policy(const Batch& minibatch) = 0;
  // The TD target r + gamma (1 - terminal) Q'(s', a') of a batch (no gradient): [B].
  virtual torch::Tensor td_target(const Batch& minibatch) = 0;

  // The critic ensemble's mean and std (over members) at obs [B, S], actions [B, A]: both [B]
  // (diagnostics; `qwm diagnose`). awr, which has no Q: V(obs) and a zero std.
  virtual search::Critic::Estimate q_estimate(const torch::Tensor& obs, const torch::Tensor& actions) = 0;

  // Policy proposals and Q for the search (valid for the agent's lifetime).
  virtual search::ActionSampler& search_sampler() = 0;
  virtual search::Critic& search_critic() = 0;

  // Everything needed to continue training: weights, targets, optimisers, temperature, RNG.
  virtual void save(torch::serialize::OutputArchive& archive) const = 0;
  // Throws std::runtime_error when the archive was written by another agent kind or shape.
  virtual void load(torch::serialize::InputArchive& archive) = 0;

  // Writes the acting policy (the Eval mode of act) as a TorchScript archive: see
  // qwm/torchscript_export.h and docs/training.md ("Export").
  virtual void export_policy(const std::string& path, const ExportMetadata& metadata) = 0;

  // Every network tensor of the agent (parameters and buffers of all its networks, the
  // temperature), in a fixed order; optimiser state and the generator are not included.
  // train.overlap acts with a copy of the agent whose tensors are refreshed with copy_networks.
  virtual std::vector<torch::Tensor> network_tensors() = 0;

  virtual const torch::Device& device() const = 0;
  // The agent's random generator (every draw of the agent and of its search sampler).
  virtual at::Generator& generator() = 0;
};

// Builds the agent named by config.agent with the config's network options; state_dim and
// action_dim come from the env or the data. Throws std::invalid_argument on bad options.
std::unique_ptr<Agent> make_agent(const RunConfig& config, int64_t state_dim, int64_t action_dim);

// Copies every network tensor of `from` into `to` (two agents built from the same config): `to`
// then acts and scores as `from` does. Throws std::invalid_argument when the two do not match.
void copy_networks(Agent& from, Agent& to);

}  // namespace qwm
