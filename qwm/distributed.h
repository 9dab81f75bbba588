#pragma once
// Processes that train together (docs/distributed.md): the rendezvous torchrun uses (RANK,
// WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT in the environment), and a process group on
// LibTorch's c10d (a TCPStore at the master, Gloo for the collectives). Every collective waits at
// most `timeout`; a peer that died or never came makes it a DistributedError, never a hang.
#include <torch/types.h>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace c10d {
class ProcessGroup;
}

namespace qwm {

// A rendezvous or collective that failed: a one-line message naming the rank and what to check.
class DistributedError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct DistributedEnv {
  int rank = 0;
  int world_size = 1;
  int local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  std::chrono::milliseconds timeout{std::chrono::seconds(60)};  // QWM_DIST_TIMEOUT_S

  bool distributed() const { return world_size > 1; }
};

// The variables torchrun sets. None set: one process. WORLD_SIZE > 1 needs RANK (0 <= RANK <
// WORLD_SIZE), MASTER_ADDR and MASTER_PORT; a bad or missing value is a DistributedError naming it.
// QWM_DIST_TIMEOUT_S unset: `default_timeout_s`.
DistributedEnv distributed_env_from_environment(int default_timeout_s = 60);

class ProcessGroup {
 public:
  // Meets the other world_size - 1 processes at master_addr:master_port (rank 0 serves the store)
  // and checks that all agree on the world size. Throws DistributedError when the master cannot
  // be reached or the others do not all arrive within env.timeout.
  explicit ProcessGroup(const DistributedEnv& env);
  ~ProcessGroup();
  ProcessGroup(const ProcessGroup&) = delete;
  ProcessGroup& operator=(const ProcessGroup&) = delete;

  int rank() const { return env_.rank; }
  int world_size() const { return env_.world_size; }

  // Replaces every tensor by its mean over the ranks, in one all-reduce of one flat buffer (the
  // tensors must be float32 and contiguous; e.g. gradients).
  void all_reduce_mean(const std::vector<torch::Tensor>& tensors);
  // Every rank gets rank `root`'s values of `tensors` (same shapes on all ranks).
  void broadcast(const std::vector<torch::Tensor>& tensors, int root = 0);
  void barrier();
  // Starts a sum all-reduce of `buffer` (float32, contiguous) in place, on the backend's own
  // threads, and returns what waits for it (a DistributedError if it failed): the overlap of
  // qwm/gradient_buckets.h.
  std::function<void()> start_all_reduce_sum(torch::Tensor buffer);
  // Point to point: `tensor` (contiguous) goes to rank `to`, which receives it into a tensor of the
  // same size and type. A send returns once the receiver has taken it.
  void send(const torch::Tensor& tensor, int to);
  void receive(torch::Tensor& tensor, int from);

 private:
  c10d::ProcessGroup& backend_for(const torch::Tensor& buffer);

  struct Impl;
  DistributedEnv env_;
  std::unique_ptr<Impl> impl_;
};

// The world of this process: a ProcessGroup when the environment names more than one process,
// else null.
std::unique_ptr<ProcessGroup> join_process_group_from_environment(int default_timeout_s = 60);

}  // namespace qwm
