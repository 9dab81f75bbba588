#pragma once
// Replay for the online learners (docs/training.md):
//   - an offline store of demonstration transitions read from a Robomimic HDF5 file,
//   - an online ring buffer of real env transitions (nothing a world model predicts enters it),
//   - symmetric sampling: every minibatch is offline_ratio demos and the rest online replay.
// Storage is preallocated tensors on the learner's device (the indices are drawn on the CPU
// generator and moved there); a batch is assembled with index_select (bulk copies) on that device.
// Checkpoints hold CPU copies, so a run can resume on another device. Terminal (success: the TD target stops) and truncation (horizon:
// the TD target bootstraps from next_obs) are kept apart: only `terminal` enters the target.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

namespace torch::serialize {
class OutputArchive;
class InputArchive;
}  // namespace torch::serialize

namespace qwm {

// A batch of transitions; rows are `count` consecutive minibatches when sampled with count > 1.
struct Batch {
  torch::Tensor obs;        // [B, S] float
  torch::Tensor actions;    // [B, A]
  torch::Tensor rewards;    // [B]
  torch::Tensor next_obs;   // [B, S]
  torch::Tensor terminals;  // [B] 1.0 where the episode ended in a TD terminal (success), else 0
  // [B] bool, only in windows that may run past an episode's end (sample_padded_windows): false on
  // the rows that pad a window after its episode's last stored step; undefined elsewhere.
  torch::Tensor valid{};  // {}: Batch{obs, actions, ...} may leave it out without a warning

  int64_t size() const { return obs.defined() ? obs.size(0) : 0; }
  // Rows [start, start + length).
  Batch slice(int64_t start, int64_t length) const;
  Batch to(const torch::Device& device) const;
  // The parts' rows one after the other.
  static Batch cat(const std::vector<Batch>& parts);
};

// Demonstrations as flat transitions plus where each demo starts (for multi-step windows).
struct DemoData {
  Batch transitions;                   // all demos concatenated, in demo order
  std::vector<int64_t> episode_starts;  // row where each demo begins
  std::vector<int64_t> episode_lengths;
  std::vector<std::string> demo_names;
  int64_t state_dim() const { return transitions.obs.size(1); }
  int64_t action_dim() const { return transitions.actions.size(1); }
};

// Reads data/demo_*/{obs/<key>, next_obs/<key>, actions, rewards, dones} of a Robomimic file.
// `filter_key` selects the demos listed in mask/<filter_key> ("" = all). The state is the
// concatenation of `obs_keys` in order. terminals = dones. Throws std::runtime_error naming the
// file and the missing/bad item.
DemoData load_robomimic_demos(const std::string& path, const std::string& filter_key,
                              const std::vector<std::string>& obs_keys);

// train.dense_reward: replaces the demos' sparse rewards by the task's dense reward on reaching
// each step's next state (the file's data/<demo>/states row t + 1, in its model_file scene); a last
// step that succeeded keeps its 1, one that did not takes the reward of its own start state (the
// state after it is not stored). The terminals become 0: success is no terminal under that reward.
// Throws std::runtime_error naming the demo when its states or model_file are missing or do not fit.
void relabel_dense_rewards(DemoData& demos, const std::string& path, const std::string& task);

// Writes demos in the same layout (obs/next_obs hold one key, `obs_key`, with the whole state;
// dones = terminals; mask/<key> lists for `filters`). For toys, tests and the reach1d quick start.
void save_robomimic_demos(const std::string& path, const DemoData& demos, const std::string& obs_key,
                          const std::vector<std::pair<std::string, std::vector<std::string>>>& filters = {});

// Where a transition sits in its episode, for windows of consecutive steps (TD-MPC2's training
// sequences): `stream` names the env it came from (one per env of every process; -1: not linked)
// and `last` says whether its episode ended with it.
struct EpisodeLink {
  int stream = -1;
  bool last = true;
};

// A fixed-capacity table of transitions (the online ring buffer, or the offline store). Each row
// may link to the next step of its episode, a newer row: since the ring overwrites the oldest row
// first, a row's successor is always still stored while the row is.
class TransitionStore {
 public:
  TransitionStore() = default;
  TransitionStore(int64_t capacity, int64_t state_dim, int64_t action_dim, torch::Device device = torch::kCPU);

  // Appends one transition (overwriting the oldest once full). obs/next_obs [S], action [A]. With
  // a link, it becomes the successor of its stream's previous row unless that one ended its episode.
  void add(const torch::Tensor& obs, const torch::Tensor& action, double reward,
           const torch::Tensor& next_obs, bool terminal, EpisodeLink link = {});
  // The stream's episode ended without a row that says so (a step that was not stored).
  void end_episode(int stream);
  // Appends many at once (rows of a Batch); used to fill the offline store. `episode_lengths`
  // (summing to the rows): the rows are whole episodes in that order, each step linked to the next.
  void add_batch(const Batch& batch, const std::vector<int64_t>& episode_lengths = {});
  // Rows `index` (int64, any shape [..]) as a batch with that leading shape flattened.
  Batch gather(const torch::Tensor& index) const;

  // `count` windows of `length` consecutive steps of one episode, drawn uniformly among the
  // stored rows that start one: row indices [length, count], time-major. Throws std::runtime_error
  // when too few rows start such a window.
  torch::Tensor window_rows(int64_t count, int64_t length, at::Generator& generator) const;
  // `count` windows of `length` steps from rows drawn uniformly among all stored ones, running past
  // an episode's end: after its last stored step a window repeats that row. Row indices
  // [length, count]; `valid` gets [length, count] bool, false on the repeats.
  torch::Tensor padded_window_rows(int64_t count, int64_t length, at::Generator& generator, torch::Tensor& valid) const;
  int64_t size() const { return size_; }
  int64_t capacity() const { return capacity_; }
  int64_t insertions() const { return insertions_; }  // every add ever made (not capped)
  int64_t state_dim() const { return state_dim_; }
  int64_t action_dim() const { return action_dim_; }
  // The stored rows in insertion order (oldest first), for inspection.
  Batch contents() const;

  void save(torch::serialize::OutputArchive& archive, const std::string& prefix) const;
  void load(torch::serialize::InputArchive& archive, const std::string& prefix);

 private:
  int64_t capacity_ = 0, state_dim_ = 0, action_dim_ = 0;
  int64_t size_ = 0, next_ = 0, insertions_ = 0;
  torch::Device device_ = torch::kCPU;
  torch::Tensor obs_, actions_, rewards_, next_obs_, terminals_;
  torch::Tensor successor_offset_;  // [capacity] int64 on the CPU: rows ahead to the next step, 0: none
  std::vector<int64_t> open_row_;   // per stream: the insertion number of its episode's last row, -1: none
};

class ReplayBuffer {
 public:
  ReplayBuffer(int64_t capacity, int64_t state_dim, int64_t action_dim, double offline_ratio,
               torch::Device device = torch::kCPU);

  // Replaces the offline store; episode_lengths as for TransitionStore::add_batch.
  void set_offline(const Batch& demos, const std::vector<int64_t>& episode_lengths = {});
  void add(const torch::Tensor& obs, const torch::Tensor& action, double reward,
           const torch::Tensor& next_obs, bool terminal, EpisodeLink link = {}) {
    online_.add(obs, action, reward, next_obs, terminal, link);
  }
  void end_episode(int stream) { online_.end_episode(stream); }

  // `count` minibatches of `batch_size` rows, concatenated ([count * batch_size]): each
  // minibatch holds round(batch_size * offline_ratio) offline rows then online rows. When one
  // side is empty the other fills the whole minibatch. Throws when both are empty.
  Batch sample(int64_t batch_size, int64_t count, at::Generator& generator) const;
  // `batch_size` windows of `length` consecutive steps of one episode (offline rows as in
  // sample()), time-major: rows [t * batch_size, (t + 1) * batch_size) are step t of every window.
  Batch sample_windows(int64_t batch_size, int64_t length, at::Generator& generator) const;
  // As sample_windows, but a window may start at any stored step and run past its episode's end,
  // where it repeats the last stored row with Batch::valid false (EfficientZero's windows).
  Batch sample_padded_windows(int64_t batch_size, int64_t length, at::Generator& generator) const;
  // Rows of each minibatch drawn from the offline store.
  int64_t offline_rows(int64_t batch_size) const;

  const TransitionStore& online() const { return online_; }
  const TransitionStore& offline() const { return offline_; }
  double offline_ratio() const { return offline_ratio_; }

  void save(torch::serialize::OutputArchive& archive) const;  // the online part only
  void load(torch::serialize::InputArchive& archive);

 private:
  TransitionStore online_, offline_;
  double offline_ratio_;
  torch::Device device_;
};

}  // namespace qwm
