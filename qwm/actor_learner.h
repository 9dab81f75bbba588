#pragma once
// Online training on several processes (docs/distributed.md, "Online training"): rank 0 is the
// learner (replay, updates, checkpoints, evaluation, the run folder) and ranks 1 .. W-1 are
// actors (envs and search, each on its own copy of the agent). Each round, every actor sends the
// steps it took and gets the learner's orders and current network weights back; the learner then
// learns from those steps while the actors take their next ones. So an actor acts one round
// behind the learner (train.actor_sync_every rounds with fewer weight broadcasts), and at most one
// round of steps per actor is in flight.
#include <torch/types.h>

#include <cstdint>
#include <vector>

#include "qwm/collector.h"  // CollectedStep

namespace qwm {

class Agent;
class ProcessGroup;
struct RunConfig;
struct TrainOptions;

// What the learner tells the actors with each round's weights.
struct ActorOrders {
  bool drain = false;    // finish the running episodes and start no new one (a checkpoint, the end)
  bool stop = false;     // the run is over: return
  bool restart = false;  // every actor is idle: restart the episode seeds and the generator here
  bool weights = true;   // the agent's network tensors follow (train.actor_sync_every)
  int64_t env_steps = 0;          // the run's env steps so far; seeds a restarting actor's generator
  std::vector<int64_t> episodes;  // per rank, the episodes that rank has played (rank 0: none)
};

// The learner's end of the link to the actors.
class ActorLink {
 public:
  ActorLink(ProcessGroup& group, int num_envs, int64_t state_dim, int64_t action_dim);

  int actors() const;  // world size - 1
  // The steps every actor took since the last orders, in rank order; ranks[i] sent steps[i].
  struct Round {
    std::vector<CollectedStep> steps;
    std::vector<int> ranks;
    bool all_idle = false;  // no actor has an episode running (only after drain orders)
  };
  Round receive_round();
  // The orders, and the agent's network tensors if orders.weights, to every actor.
  void send_orders(const ActorOrders& orders, Agent& agent);

 private:
  ProcessGroup& group_;
  int num_envs_;
  int64_t state_dim_, action_dim_;
};

// An actor (rank > 0): collects with config.train.num_envs envs until the learner's stop order.
// options.on_env_step sees every transition it sends. Returns the env steps it took.
int64_t run_actor(const RunConfig& config, const TrainOptions& options, ProcessGroup& group);

}  // namespace qwm
