#pragma once
// Replay for pixel tasks (two cameras, proprioception, a language instruction), the pixel twin of
// qwm/replay.h: an offline store of demonstrations, an online ring buffer, symmetric sampling.
//
// Storage: every image is stored ONCE, as uint8 HWC, in a ring of frame rows. A row holds one
// time step's observation (an image per camera, proprio, the episode's instruction tokens) and,
// when the step has a successor, the transition leaving it (action, reward, terminal) plus the row
// of its next observation. An episode of T transitions takes T + 1 rows: its last step's next
// observation is one extra row, never a second copy of every frame. Bulk episodes (demos) occupy
// consecutive rows, so next(row) = row + 1; the online API also accepts several envs' episodes
// interleaved (one `stream` per env), in which case next(row) is the row that stream wrote next.
//
// Overwriting: the ring overwrites the oldest frame rows in write order. A transition's next row
// is always written after the transition's own row, so it is overwritten after it: a stored
// transition can never point at a frame of another episode (when a row is rewritten its old
// transition is dropped; a stream whose last frame was overwritten before its next step arrives
// simply loses that one transition). Only rows flagged valid are ever sampled.
//
// Frame stacking (spec.frame_stack = k > 1) happens when sampling, never in storage: each row also
// links to the previous frame of its episode, and a sampled observation is the k most recent
// frames, oldest first on the channel axis, the episode's first frame repeated before its start
// (what FrameHistory below gives the acting side). A link whose frame has been
// overwritten is cut there, as at an episode start.
//
// Memory (bytes_per_transition): per frame row
//   cameras * S * S * 3 (uint8 images) + 4 P (proprio) + 4 A (action) + 4 (reward) + 4 (terminal)
//   + 8 (next row) + 8 (write stamp) + 16 (previous row and its stamp) + 1 (valid flag)
//   + 8 L (instruction tokens, int64), whatever the frame stack.
// Two 64 x 64 cameras, P = 9, A = 7, L = 0: 24,576 + 105 = 24,681 bytes per row, so 100,000 rows
// take 2,468,100,000 bytes (2.47 GB, 2.30 GiB), within 3 GB. With L = 32 tokens: 24,937 bytes per
// row, 2.49 GB. An episode of T transitions uses T + 1 rows (1 % more at T = 100).
// Storage is preallocated CPU tensors; a batch is gathered with index_select (bulk copies, into a
// reusable batch with sample_into), then moved to the learner's device with PixelBatch::to.
#include <ATen/core/Generator.h>
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "models/pixel_encoder.h"

namespace torch::serialize {
class OutputArchive;
class InputArchive;
}  // namespace torch::serialize

namespace qwm {

// What one frame row holds. The camera order is the order of PixelObservation::images.
struct PixelReplaySpec {
  std::vector<std::string> cameras{"agentview_rgb", "eye_in_hand_rgb"};
  int64_t image_size = 64;      // H = W
  int64_t image_channels = 3;   // C of one stored image (frame stacking happens after sampling)
  int64_t proprio_dim = 0;      // P (>= 0)
  int64_t action_dim = 0;       // A (required, > 0)
  int64_t max_tokens = 0;       // L: instruction tokens per episode, right-padded with 0; 0 = none
  int64_t frame_stack = 1;      // k frames per sampled image: C = image_channels * k in a batch

  // Throws std::invalid_argument naming the bad field.
  void validate() const;
};

// Bytes of one stored frame row (= one transition, plus one row per episode), by the formula in
// the file comment: bytes_per_transition(64, 2, 9) = 24,681.
int64_t bytes_per_transition(int64_t image_size, int64_t cameras, int64_t proprio_dim,
                             int64_t action_dim = 7, int64_t max_tokens = 0);
int64_t bytes_per_transition(const PixelReplaySpec& spec);

// A batch of pixel transitions; rows are `count` consecutive minibatches when sampled with count > 1.
struct PixelBatch {
  // images: per camera uint8 [B, S, S, C * frame_stack]; proprio float [B, P] ([B, 0] when P = 0); tokens int64
  // [B, L] (undefined when L = 0; next_obs.tokens = obs.tokens, the episode's instruction).
  models::PixelObservation obs, next_obs;
  torch::Tensor actions;    // [B, A] float
  torch::Tensor rewards;    // [B] float
  torch::Tensor terminals;  // [B] float, 1 where the step ended in a TD terminal (success), else 0

  int64_t size() const { return actions.defined() ? actions.size(0) : 0; }
  PixelBatch slice(int64_t start, int64_t length) const;  // rows [start, start + length)
  PixelBatch to(const torch::Device& device) const;
};

// One demonstration as in-memory arrays (what a dataset reader hands over). T transitions; the
// frames (images and proprio) have either T + 1 rows (the last one is the final next observation)
// or T rows, as in LIBERO files, which hold no next_obs: then the last frame is repeated once as
// the final next observation (harmless when dones[T - 1] = 1, as in every LIBERO demo, since the
// TD target does not read the next observation of a terminal step).
struct PixelDemo {
  std::vector<torch::Tensor> images;  // per camera (spec order): uint8 [T + 1 or T, S, S, C]
  torch::Tensor proprio;              // float [frames, P]; may be undefined when P = 0
  torch::Tensor actions;              // [T, A]
  torch::Tensor rewards;              // [T]
  torch::Tensor dones;                // [T]; > 0.5 is a TD terminal
  torch::Tensor tokens;               // int64 [L'] (L' <= spec.max_tokens) or undefined
  std::string name;                   // e.g. "demo_3", for error messages
};

// Images [N, H, W, C] uint8 -> [N, size, size, C] uint8 (area averaging; for LIBERO's 128 px
// frames at a 64 px encoder). Returns the input when it already has that size.
torch::Tensor resize_images(const torch::Tensor& images, int64_t size);

// The LIBERO reader (envs/dataset, being written elsewhere) plugs in here: it should produce one
// PixelDemo per data/demo_i, with images = {obs/agentview_rgb, obs/eye_in_hand_rgb} (uint8
// [T, 128, 128, 3], passed through resize_images to spec.image_size), proprio = the low-dim obs
// keys concatenated, actions, rewards, dones, and tokens = the instruction's token ids; then
// `PixelReplayBuffer::set_offline(demos)` (or make_pixel_demo_store) fills the offline store.
// Every array is checked against the spec (shape, dtype, frame counts): std::invalid_argument
// naming the demo and the array otherwise.

// A fixed-capacity ring of frame rows (the online buffer, or the offline store).
class PixelTransitionStore {
 public:
  PixelTransitionStore() = default;
  // capacity_frames >= 2 rows, preallocated (images uninitialised until written).
  PixelTransitionStore(PixelReplaySpec spec, int64_t capacity_frames);

  // Online, step by step. `stream` (>= 0) names one env of a vectorised env, so that several
  // episodes can be written interleaved. begin_episode stores the first observation (images per
  // camera [S, S, C] or [1, S, S, C], proprio [P] or [1, P], tokens [L'] or [1, L'] or undefined)
  // and ends the stream's previous episode. add_step stores the next observation as a new row and
  // the transition (action [A], reward, terminal) from the stream's previous row to it.
  void begin_episode(int64_t stream, const models::PixelObservation& first);
  void add_step(int64_t stream, const torch::Tensor& action, double reward, bool terminal,
                const models::PixelObservation& next);
  // A whole episode at once on consecutive rows (index_copy_, no per-row work).
  void add_episode(const PixelDemo& demo);

  // Transitions starting at frame rows `rows` (int64, any shape, flattened): obs from those rows,
  // next_obs from their next rows (each with its frame_stack - 1 predecessors stacked in front).
  // Every row must be valid (see transition_rows).
  PixelBatch gather(const torch::Tensor& rows) const;
  // The same into rows [offset, offset + rows.numel()) of `out` (index_select_out, no allocation);
  // `out` must come from allocate_pixel_batch(spec(), n >= offset + rows.numel()).
  void gather_into(const torch::Tensor& rows, PixelBatch& out, int64_t offset = 0) const;
  // The rows that start a stored transition, int64 [transitions()], ascending (cached until the
  // next write).
  const torch::Tensor& transition_rows() const;
  // The next-observation row of each of `rows` (int64, same shape).
  torch::Tensor next_rows(const torch::Tensor& rows) const;
  // Write stamp of each of `rows`: the number of frames written before it (a global frame
  // index, increasing along an episode), for inspection and tests.
  torch::Tensor frame_stamps(const torch::Tensor& rows) const;
  // The row of the frame before each of `rows` in its episode; the row itself at an episode's
  // first frame or where that frame has been overwritten.
  torch::Tensor previous_rows(const torch::Tensor& rows) const;

  int64_t transitions() const { return transition_rows().size(0); }
  int64_t frames() const { return frames_; }                  // rows holding a frame
  int64_t capacity() const { return capacity_; }
  int64_t frames_written() const { return frames_written_; }  // every frame ever written
  int64_t lost_transitions() const { return lost_; }          // add_step whose previous frame was gone
  int64_t bytes() const;                                       // bytes of every stored tensor
  const PixelReplaySpec& spec() const { return spec_; }

  // Every stored row, the ring position and the env streams, under `prefix` (checkpoints). load
  // throws std::runtime_error when the archive's layout or capacity differs from this store's.
  void save(torch::serialize::OutputArchive& archive, const std::string& prefix) const;
  void load(torch::serialize::InputArchive& archive, const std::string& prefix);

 private:
  struct Stream {
    int64_t row = -1, stamp = -1;
    torch::Tensor tokens;  // [L] of the current episode
  };
  torch::Tensor token_row(const torch::Tensor& tokens, const std::string& where) const;
  // Writes one frame (images [1, S, S, C] per camera, proprio [1, P], tokens [L]) at the next row,
  // linked to the episode's previous frame (row, stamp), or to none with previous_stamp = -1.
  int64_t write_frame(const models::PixelObservation& frame, const torch::Tensor& tokens, int64_t previous_row,
                      int64_t previous_stamp, const std::string& where);
  // Images of `rows` with their predecessors stacked in front, into destination rows [offset, +n).
  void gather_stacked_images(const torch::Tensor& rows, PixelBatch& out, bool next, int64_t offset) const;
  void check_frame(const models::PixelObservation& frame, const std::string& where) const;

  PixelReplaySpec spec_;
  int64_t capacity_ = 0, next_ = 0, frames_ = 0, frames_written_ = 0, lost_ = 0;
  std::vector<torch::Tensor> images_;                        // per camera uint8 [F, S, S, C]
  torch::Tensor proprio_, tokens_;                           // [F, P] float, [F, L] int64
  torch::Tensor actions_, rewards_, terminals_;              // [F, A], [F], [F] float
  torch::Tensor next_row_, stamp_, valid_;                   // [F] int64, int64, bool
  torch::Tensor previous_row_, previous_stamp_;              // [F] int64: the episode's frame before
  std::vector<Stream> streams_;
  mutable torch::Tensor transition_rows_;
  mutable bool rows_dirty_ = true;
};

// An uninitialised batch of n transitions shaped by `spec` (CPU; obs and next_obs share tokens;
// images with C = image_channels * frame_stack).
PixelBatch allocate_pixel_batch(const PixelReplaySpec& spec, int64_t n);

// The offline store of `demos`, sized to hold exactly their frames (T + 1 rows per demo).
PixelTransitionStore make_pixel_demo_store(const PixelReplaySpec& spec, const std::vector<PixelDemo>& demos);

// The acting side of frame stacking: one episode's last k frames per camera, as the replay
// stacks them (oldest first on the channel axis, the first frame repeated before the start).
class FrameHistory {
 public:
  explicit FrameHistory(int64_t frames);
  // The episode's first observation (images [1, S, S, C] per camera); returns it stacked.
  models::PixelObservation start(const models::PixelObservation& first);
  // The next observation of the same episode; returns it stacked (proprio, tokens as given).
  models::PixelObservation push(const models::PixelObservation& next);

 private:
  models::PixelObservation stacked(const models::PixelObservation& latest) const;
  int64_t frames_;
  std::vector<std::vector<torch::Tensor>> recent_;  // per camera, the last k images, oldest first
};

class PixelReplayBuffer {
 public:
  PixelReplayBuffer(PixelReplaySpec spec, int64_t capacity_frames, double offline_ratio);

  void set_offline(const std::vector<PixelDemo>& demos);  // replaces the offline store
  void begin_episode(int64_t stream, const models::PixelObservation& first) { online_.begin_episode(stream, first); }
  void add_step(int64_t stream, const torch::Tensor& action, double reward, bool terminal,
                const models::PixelObservation& next) {
    online_.add_step(stream, action, reward, terminal, next);
  }

  // As ReplayBuffer::sample: `count` minibatches of `batch_size` rows, each holding
  // round(batch_size * offline_ratio) offline transitions then online ones; one empty side is
  // filled by the other; throws when both are empty.
  PixelBatch sample(int64_t batch_size, int64_t count, at::Generator& generator) const;
  // The same, written into `out`, whose storage is reused when it already has count * batch_size
  // rows of this spec (else it is allocated once). Avoids allocating ~25 kB per row per call; the
  // caller must not keep an earlier batch that shares `out`'s storage (e.g. a CPU batch still in
  // use), since it is overwritten.
  void sample_into(int64_t batch_size, int64_t count, at::Generator& generator, PixelBatch& out) const;
  int64_t offline_rows(int64_t batch_size) const;

  // The online store (the demos come back from their file).
  void save(torch::serialize::OutputArchive& archive) const { online_.save(archive, "pixel_replay/online/"); }
  void load(torch::serialize::InputArchive& archive) { online_.load(archive, "pixel_replay/online/"); }

  const PixelTransitionStore& online() const { return online_; }
  const PixelTransitionStore& offline() const { return offline_; }
  double offline_ratio() const { return offline_ratio_; }

 private:
  PixelReplaySpec spec_;
  PixelTransitionStore online_, offline_;
  double offline_ratio_;
};

}  // namespace qwm
