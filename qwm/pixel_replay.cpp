#include "qwm/pixel_replay.h"

#include <torch/serialize.h>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

namespace qwm {

namespace {

std::string shape_of(const torch::Tensor& t) {
  if (!t.defined()) return "<undefined>";
  std::string text = "[";
  for (int64_t d = 0; d < t.dim(); ++d) text += (d ? ", " : "") + std::to_string(t.size(d));
  return text + "]";
}

void require(bool condition, const std::string& message) {
  if (!condition) throw std::invalid_argument(message);
}

// Applies f to every tensor of the batch (undefined tensors stay undefined).
template <class F>
PixelBatch map_batch(const PixelBatch& b, F f) {
  auto g = [&](const torch::Tensor& t) { return t.defined() ? f(t) : torch::Tensor(); };
  auto obs = [&](const models::PixelObservation& o) {
    models::PixelObservation out;
    for (const auto& image : o.images) out.images.push_back(g(image));
    out.proprio = g(o.proprio);
    out.tokens = g(o.tokens);
    return out;
  };
  return {obs(b.obs), obs(b.next_obs), g(b.actions), g(b.rewards), g(b.terminals)};
}

const auto kLongCpu = torch::TensorOptions().dtype(torch::kLong);

}  // namespace

// ---------------------------------------------------------------------------------------------
// Spec, sizes, batches

void PixelReplaySpec::validate() const {
  if (cameras.empty()) throw std::invalid_argument("PixelReplaySpec.cameras is empty: name at least one camera");
  std::set<std::string> seen;
  for (const auto& name : cameras) {
    if (name.empty()) throw std::invalid_argument("PixelReplaySpec.cameras holds an empty name");
    if (!seen.insert(name).second) throw std::invalid_argument(fmt::format("PixelReplaySpec.cameras lists '{}' twice", name));
  }
  if (image_size < 1) throw std::invalid_argument(fmt::format("PixelReplaySpec.image_size must be > 0, got {}", image_size));
  if (image_channels < 1)
    throw std::invalid_argument(fmt::format("PixelReplaySpec.image_channels must be > 0, got {}", image_channels));
  if (proprio_dim < 0) throw std::invalid_argument(fmt::format("PixelReplaySpec.proprio_dim must be >= 0, got {}", proprio_dim));
  if (action_dim < 1) throw std::invalid_argument(fmt::format("PixelReplaySpec.action_dim must be > 0, got {}", action_dim));
  if (max_tokens < 0) throw std::invalid_argument(fmt::format("PixelReplaySpec.max_tokens must be >= 0, got {}", max_tokens));
  if (frame_stack < 1) throw std::invalid_argument(fmt::format("PixelReplaySpec.frame_stack must be >= 1, got {}", frame_stack));
}

int64_t bytes_per_transition(int64_t image_size, int64_t cameras, int64_t proprio_dim, int64_t action_dim,
                             int64_t max_tokens) {
  const int64_t images = cameras * image_size * image_size * 3;
  const int64_t floats = 4 * (proprio_dim + action_dim + 2);  // proprio, action, reward, terminal
  const int64_t bookkeeping = 8 + 8 + 16 + 1;                 // next row, stamp, previous row + stamp, valid
  return images + floats + bookkeeping + 8 * max_tokens;
}

int64_t bytes_per_transition(const PixelReplaySpec& spec) {
  const int64_t per_channel_images = static_cast<int64_t>(spec.cameras.size()) * spec.image_size * spec.image_size;
  return bytes_per_transition(spec.image_size, static_cast<int64_t>(spec.cameras.size()), spec.proprio_dim,
                              spec.action_dim, spec.max_tokens) +
         per_channel_images * (spec.image_channels - 3);
}

PixelBatch PixelBatch::slice(int64_t start, int64_t length) const {
  return map_batch(*this, [&](const torch::Tensor& t) { return t.narrow(0, start, length); });
}

PixelBatch PixelBatch::to(const torch::Device& device) const {
  return map_batch(*this, [&](const torch::Tensor& t) { return t.to(device); });
}

torch::Tensor resize_images(const torch::Tensor& images, int64_t size) {
  require(images.defined() && images.dim() == 4,
          "resize_images: expected images [N, H, W, C], got " + shape_of(images));
  require(size > 0, fmt::format("resize_images: size must be > 0, got {}", size));
  if (images.size(1) == size && images.size(2) == size) return images;
  torch::NoGradGuard no_grad;
  const auto pooled = torch::adaptive_avg_pool2d(images.permute({0, 3, 1, 2}).to(torch::kFloat32), {size, size});
  return pooled.round().clamp(0, 255).to(torch::kUInt8).permute({0, 2, 3, 1}).contiguous();
}

// ---------------------------------------------------------------------------------------------
// PixelTransitionStore

PixelTransitionStore::PixelTransitionStore(PixelReplaySpec spec, int64_t capacity_frames)
    : spec_(std::move(spec)), capacity_(capacity_frames) {
  spec_.validate();
  if (capacity_frames < 2)
    throw std::invalid_argument(fmt::format("pixel replay: capacity {} frames must be >= 2", capacity_frames));
  const int64_t s = spec_.image_size, f = capacity_;
  for (size_t k = 0; k < spec_.cameras.size(); ++k)
    images_.push_back(torch::empty({f, s, s, spec_.image_channels}, torch::kUInt8));
  const auto floats = torch::TensorOptions().dtype(torch::kFloat32);
  proprio_ = torch::zeros({f, spec_.proprio_dim}, floats);
  tokens_ = torch::zeros({f, spec_.max_tokens}, kLongCpu);
  actions_ = torch::zeros({f, spec_.action_dim}, floats);
  rewards_ = torch::zeros({f}, floats);
  terminals_ = torch::zeros({f}, floats);
  next_row_ = torch::zeros({f}, kLongCpu);
  stamp_ = torch::full({f}, -1, kLongCpu);
  valid_ = torch::zeros({f}, torch::kBool);
  previous_row_ = torch::arange(f, kLongCpu);
  previous_stamp_ = torch::full({f}, -1, kLongCpu);
}

void PixelTransitionStore::save(torch::serialize::OutputArchive& archive, const std::string& prefix) const {
  const int64_t n = frames_;  // rows [0, frames_) hold frames: the ring fills from row 0
  // A copy of the used rows: an archive of a view would hold the whole preallocated storage.
  const auto used = [n](const torch::Tensor& t) { return t.narrow(0, 0, n).clone(); };
  archive.write(prefix + "meta", torch::tensor({capacity_, next_, frames_, frames_written_, lost_, spec_.image_size,
                                                spec_.proprio_dim, spec_.action_dim, spec_.max_tokens,
                                                static_cast<int64_t>(images_.size())},
                                               torch::kLong));
  for (size_t k = 0; k < images_.size(); ++k) archive.write(prefix + "images" + std::to_string(k), used(images_[k]));
  archive.write(prefix + "proprio", used(proprio_));
  archive.write(prefix + "tokens", used(tokens_));
  archive.write(prefix + "actions", used(actions_));
  archive.write(prefix + "rewards", used(rewards_));
  archive.write(prefix + "terminals", used(terminals_));
  archive.write(prefix + "next_row", used(next_row_));
  archive.write(prefix + "stamp", used(stamp_));
  archive.write(prefix + "valid", used(valid_));
  archive.write(prefix + "previous_row", used(previous_row_));
  archive.write(prefix + "previous_stamp", used(previous_stamp_));
  std::vector<int64_t> streams;
  for (const auto& stream : streams_) streams.insert(streams.end(), {stream.row, stream.stamp});
  archive.write(prefix + "streams", torch::tensor(streams, torch::kLong));
  for (size_t i = 0; i < streams_.size(); ++i)
    archive.write(prefix + "stream_tokens" + std::to_string(i),
                  streams_[i].tokens.defined() ? streams_[i].tokens : torch::zeros({0}, kLongCpu));
}

void PixelTransitionStore::load(torch::serialize::InputArchive& archive, const std::string& prefix) {
  torch::Tensor meta;
  archive.read(prefix + "meta", meta);
  if (meta.numel() != 10) throw std::runtime_error("pixel replay checkpoint: bad metadata");
  const auto m = meta.accessor<int64_t, 1>();
  if (m[0] != capacity_ || m[5] != spec_.image_size || m[6] != spec_.proprio_dim || m[7] != spec_.action_dim ||
      m[8] != spec_.max_tokens || m[9] != static_cast<int64_t>(images_.size())) {
    throw std::runtime_error(fmt::format(
        "pixel replay checkpoint holds capacity {}, {} px, proprio {}, action {}, {} tokens, {} cameras; this run has "
        "{}, {}, {}, {}, {}, {}: resume with the run's own config",
        m[0], m[5], m[6], m[7], m[8], m[9], capacity_, spec_.image_size, spec_.proprio_dim, spec_.action_dim,
        spec_.max_tokens, images_.size()));
  }
  const int64_t n = m[2];
  auto read_into = [&](const std::string& key, torch::Tensor& store) {
    torch::Tensor rows;
    archive.read(prefix + key, rows);
    store.narrow(0, 0, n).copy_(rows);
  };
  for (size_t k = 0; k < images_.size(); ++k) read_into("images" + std::to_string(k), images_[k]);
  read_into("proprio", proprio_);
  read_into("tokens", tokens_);
  read_into("actions", actions_);
  read_into("rewards", rewards_);
  read_into("terminals", terminals_);
  read_into("next_row", next_row_);
  read_into("stamp", stamp_);
  read_into("valid", valid_);
  read_into("previous_row", previous_row_);
  read_into("previous_stamp", previous_stamp_);
  next_ = m[1];
  frames_ = n;
  frames_written_ = m[3];
  lost_ = m[4];
  torch::Tensor streams;
  archive.read(prefix + "streams", streams);
  streams_.assign(static_cast<size_t>(streams.numel() / 2), Stream{});
  for (size_t i = 0; i < streams_.size(); ++i) {
    streams_[i].row = streams[2 * i].item<int64_t>();
    streams_[i].stamp = streams[2 * i + 1].item<int64_t>();
    torch::Tensor tokens;
    archive.read(prefix + "stream_tokens" + std::to_string(i), tokens);
    if (tokens.numel() > 0) streams_[i].tokens = tokens;
  }
  rows_dirty_ = true;
}

int64_t PixelTransitionStore::bytes() const {
  int64_t total = 0;
  for (const auto& image : images_) total += image.nbytes();
  for (const auto* t : {&proprio_, &tokens_, &actions_, &rewards_, &terminals_, &next_row_, &stamp_, &valid_,
                        &previous_row_, &previous_stamp_})
    if (t->defined()) total += t->nbytes();
  return total;
}

torch::Tensor PixelTransitionStore::token_row(const torch::Tensor& tokens, const std::string& where) const {
  const int64_t length = spec_.max_tokens;
  if (!tokens.defined() || tokens.numel() == 0) return torch::zeros({length}, kLongCpu);
  require(tokens.dim() == 1 || (tokens.dim() == 2 && tokens.size(0) == 1),
          fmt::format("{}: expected instruction tokens [L] or [1, L], got {}", where, shape_of(tokens)));
  const auto flat = tokens.reshape({-1}).to(torch::kLong).cpu();
  require(flat.numel() <= length,
          fmt::format("{}: {} instruction tokens but the replay holds max_tokens = {} (raise replay max_tokens)",
                      where, flat.numel(), length));
  require(flat.min().item<int64_t>() >= 0, fmt::format("{}: instruction token ids must be >= 0", where));
  auto row = torch::zeros({length}, kLongCpu);
  row.narrow(0, 0, flat.numel()).copy_(flat);
  return row;
}

void PixelTransitionStore::check_frame(const models::PixelObservation& frame, const std::string& where) const {
  require(frame.images.size() == spec_.cameras.size(),
          fmt::format("{}: {} camera images, the replay stores {} ({})", where, frame.images.size(),
                      spec_.cameras.size(), fmt::join(spec_.cameras, ", ")));
  const int64_t s = spec_.image_size, c = spec_.image_channels;
  for (size_t k = 0; k < frame.images.size(); ++k) {
    const auto& image = frame.images[k];
    require(image.defined() && image.scalar_type() == torch::kUInt8 &&
                ((image.dim() == 3 && image.size(0) == s && image.size(1) == s && image.size(2) == c) ||
                 (image.dim() == 4 && image.size(0) == 1 && image.size(1) == s && image.size(2) == s &&
                  image.size(3) == c)),
            fmt::format("{}: camera '{}' image must be uint8 [{}, {}, {}] (HWC), got {} {}", where, spec_.cameras[k],
                        s, s, c, image.defined() ? std::string(c10::toString(image.scalar_type())) : "",
                        shape_of(image)));
  }
  if (spec_.proprio_dim > 0)
    require(frame.proprio.defined() && frame.proprio.numel() == spec_.proprio_dim,
            fmt::format("{}: proprio must hold {} values, got {}", where, spec_.proprio_dim, shape_of(frame.proprio)));
}

int64_t PixelTransitionStore::write_frame(const models::PixelObservation& frame, const torch::Tensor& tokens,
                                          int64_t previous_row, int64_t previous_stamp, const std::string& where) {
  check_frame(frame, where);
  torch::NoGradGuard no_grad;
  const int64_t row = next_;
  for (size_t k = 0; k < images_.size(); ++k) images_[k][row].copy_(frame.images[k].reshape(images_[k][row].sizes()));
  if (spec_.proprio_dim > 0) proprio_[row].copy_(frame.proprio.reshape({spec_.proprio_dim}));
  if (spec_.max_tokens > 0) tokens_[row].copy_(tokens);
  valid_.data_ptr<bool>()[row] = false;
  stamp_.data_ptr<int64_t>()[row] = frames_written_;
  previous_row_.data_ptr<int64_t>()[row] = previous_stamp >= 0 ? previous_row : row;
  previous_stamp_.data_ptr<int64_t>()[row] = previous_stamp;
  next_ = (next_ + 1) % capacity_;
  frames_ = std::min(frames_ + 1, capacity_);
  ++frames_written_;
  rows_dirty_ = true;
  return row;
}

void PixelTransitionStore::begin_episode(int64_t stream, const models::PixelObservation& first) {
  if (capacity_ == 0) throw std::logic_error("PixelTransitionStore::begin_episode on an empty store");
  require(stream >= 0 && stream < (1 << 20), fmt::format("pixel replay: stream {} must be in [0, 2^20)", stream));
  if (static_cast<size_t>(stream) >= streams_.size()) streams_.resize(stream + 1);
  const std::string where = fmt::format("pixel replay begin_episode (stream {})", stream);
  Stream& s = streams_[stream];
  s.tokens = token_row(first.tokens, where);
  s.row = write_frame(first, s.tokens, /*previous_row=*/-1, /*previous_stamp=*/-1, where);
  s.stamp = frames_written_ - 1;
}

void PixelTransitionStore::add_step(int64_t stream, const torch::Tensor& action, double reward, bool terminal,
                                    const models::PixelObservation& next) {
  if (stream < 0 || static_cast<size_t>(stream) >= streams_.size() || streams_[stream].row < 0)
    throw std::logic_error(fmt::format("pixel replay add_step: stream {} has no episode; call begin_episode first", stream));
  const std::string where = fmt::format("pixel replay add_step (stream {})", stream);
  require(action.defined() && action.numel() == spec_.action_dim,
          fmt::format("{}: action must hold {} values, got {}", where, spec_.action_dim, shape_of(action)));
  Stream& s = streams_[stream];
  const int64_t previous = s.row, previous_stamp = s.stamp;
  const int64_t row = write_frame(next, s.tokens, previous, previous_stamp, where);
  // The previous frame may have been overwritten meanwhile (ring smaller than the interleaving).
  if (stamp_.data_ptr<int64_t>()[previous] == previous_stamp) {
    torch::NoGradGuard no_grad;
    actions_[previous].copy_(action.reshape({spec_.action_dim}));
    rewards_.data_ptr<float>()[previous] = static_cast<float>(reward);
    terminals_.data_ptr<float>()[previous] = terminal ? 1.f : 0.f;
    next_row_.data_ptr<int64_t>()[previous] = row;
    valid_.data_ptr<bool>()[previous] = true;
  } else {
    ++lost_;
  }
  s.row = row;
  s.stamp = frames_written_ - 1;
}

void PixelTransitionStore::add_episode(const PixelDemo& demo) {
  if (capacity_ == 0) throw std::logic_error("PixelTransitionStore::add_episode on an empty store");
  const std::string where = fmt::format("pixel demo '{}'", demo.name.empty() ? "?" : demo.name);
  require(demo.actions.defined() && demo.actions.dim() == 2 && demo.actions.size(1) == spec_.action_dim &&
              demo.actions.size(0) >= 1,
          fmt::format("{}: actions must be [T >= 1, {}], got {}", where, spec_.action_dim, shape_of(demo.actions)));
  const int64_t steps = demo.actions.size(0);
  require(demo.rewards.defined() && demo.rewards.numel() == steps,
          fmt::format("{}: rewards must hold T = {} values, got {}", where, steps, shape_of(demo.rewards)));
  require(demo.dones.defined() && demo.dones.numel() == steps,
          fmt::format("{}: dones must hold T = {} values, got {}", where, steps, shape_of(demo.dones)));
  require(demo.images.size() == spec_.cameras.size(),
          fmt::format("{}: {} camera arrays, the replay stores {} ({})", where, demo.images.size(),
                      spec_.cameras.size(), fmt::join(spec_.cameras, ", ")));
  const int64_t s = spec_.image_size, c = spec_.image_channels;
  const int64_t given = demo.images.front().defined() && demo.images.front().dim() >= 1 ? demo.images.front().size(0) : -1;
  require(given == steps + 1 || given == steps,
          fmt::format("{}: camera '{}' has {} frames for T = {} actions: expected T + 1 (with the final next "
                      "observation) or T (it is then repeated)",
                      where, spec_.cameras[0], given, steps));
  for (size_t k = 0; k < demo.images.size(); ++k) {
    const auto& image = demo.images[k];
    require(image.defined() && image.scalar_type() == torch::kUInt8 && image.dim() == 4 && image.size(0) == given &&
                image.size(1) == s && image.size(2) == s && image.size(3) == c,
            fmt::format("{}: camera '{}' images must be uint8 [{}, {}, {}, {}] (HWC; resize_images changes the "
                        "size), got {} {}",
                        where, spec_.cameras[k], given, s, s, c,
                        image.defined() ? std::string(c10::toString(image.scalar_type())) : "", shape_of(image)));
  }
  if (spec_.proprio_dim > 0)
    require(demo.proprio.defined() && demo.proprio.dim() == 2 && demo.proprio.size(0) == given &&
                demo.proprio.size(1) == spec_.proprio_dim,
            fmt::format("{}: proprio must be [{}, {}], got {}", where, given, spec_.proprio_dim, shape_of(demo.proprio)));
  const int64_t rows_needed = steps + 1;
  require(rows_needed <= capacity_,
          fmt::format("{}: {} frames exceed the replay capacity {}", where, rows_needed, capacity_));
  const torch::Tensor tokens = token_row(demo.tokens, where);

  torch::NoGradGuard no_grad;
  auto with_final = [&](const torch::Tensor& t) {  // [given, ...] -> [T + 1, ...]
    return given == rows_needed ? t : torch::cat({t, t.narrow(0, given - 1, 1)});
  };
  const auto rows = (torch::arange(rows_needed, kLongCpu) + next_).remainder(capacity_);
  const auto starts = rows.narrow(0, 0, steps), successors = rows.narrow(0, 1, steps);
  for (size_t k = 0; k < images_.size(); ++k) images_[k].index_copy_(0, rows, with_final(demo.images[k].cpu()));
  if (spec_.proprio_dim > 0) proprio_.index_copy_(0, rows, with_final(demo.proprio.to(torch::kFloat32).cpu()));
  if (spec_.max_tokens > 0) tokens_.index_copy_(0, rows, tokens.unsqueeze(0).expand({rows_needed, spec_.max_tokens}));
  actions_.index_copy_(0, starts, demo.actions.to(torch::kFloat32).cpu());
  rewards_.index_copy_(0, starts, demo.rewards.to(torch::kFloat32).cpu().reshape({steps}));
  terminals_.index_copy_(0, starts, (demo.dones.to(torch::kFloat32).cpu().reshape({steps}) > 0.5).to(torch::kFloat32));
  next_row_.index_copy_(0, starts, successors);
  valid_.index_fill_(0, starts, true);
  valid_.index_fill_(0, rows.narrow(0, steps, 1), false);
  stamp_.index_copy_(0, rows, torch::arange(rows_needed, kLongCpu) + frames_written_);
  previous_row_.index_copy_(0, successors, starts);
  previous_stamp_.index_copy_(0, successors, torch::arange(steps, kLongCpu) + frames_written_);
  previous_row_.index_copy_(0, rows.narrow(0, 0, 1), rows.narrow(0, 0, 1));
  previous_stamp_.index_fill_(0, rows.narrow(0, 0, 1), -1);
  next_ = (next_ + rows_needed) % capacity_;
  frames_ = std::min(frames_ + rows_needed, capacity_);
  frames_written_ += rows_needed;
  rows_dirty_ = true;
}

const torch::Tensor& PixelTransitionStore::transition_rows() const {
  if (rows_dirty_) {
    transition_rows_ = valid_.defined() ? valid_.nonzero().reshape({-1}) : torch::empty({0}, kLongCpu);
    rows_dirty_ = false;
  }
  return transition_rows_;
}

torch::Tensor PixelTransitionStore::next_rows(const torch::Tensor& rows) const {
  return next_row_.index_select(0, rows.reshape({-1})).reshape(rows.sizes());
}

torch::Tensor PixelTransitionStore::frame_stamps(const torch::Tensor& rows) const {
  return stamp_.index_select(0, rows.reshape({-1})).reshape(rows.sizes());
}

torch::Tensor PixelTransitionStore::previous_rows(const torch::Tensor& rows) const {
  const auto flat = rows.reshape({-1});
  const auto previous = previous_row_.index_select(0, flat);
  const auto expected = previous_stamp_.index_select(0, flat);
  // Linked and not overwritten since: the previous row still holds the frame written at that stamp.
  const auto kept = expected.ge(0).logical_and(stamp_.index_select(0, previous).eq(expected));
  return torch::where(kept, previous, flat).reshape(rows.sizes());
}

void PixelTransitionStore::gather_stacked_images(const torch::Tensor& rows, PixelBatch& out, bool next,
                                                 int64_t offset) const {
  const int64_t k = spec_.frame_stack, n = rows.numel(), s = spec_.image_size, c = spec_.image_channels;
  std::vector<torch::Tensor> lags(static_cast<size_t>(k));  // lags[k - 1] = rows, oldest first
  lags.back() = rows;
  for (int64_t j = k - 1; j > 0; --j) lags[j - 1] = previous_rows(lags[j]);
  const auto index = torch::cat(lags);
  auto& images = next ? out.next_obs.images : out.obs.images;
  for (size_t camera = 0; camera < images_.size(); ++camera) {
    const auto frames = images_[camera].index_select(0, index).view({k, n, s, s, c});
    images[camera].narrow(0, offset, n).view({n, s, s, k, c}).copy_(frames.permute({1, 2, 3, 0, 4}));
  }
}

PixelBatch allocate_pixel_batch(const PixelReplaySpec& spec, int64_t n) {
  PixelBatch batch;
  const int64_t s = spec.image_size;
  const int64_t channels = spec.image_channels * spec.frame_stack;
  for (size_t k = 0; k < spec.cameras.size(); ++k) {
    batch.obs.images.push_back(torch::empty({n, s, s, channels}, torch::kUInt8));
    batch.next_obs.images.push_back(torch::empty({n, s, s, channels}, torch::kUInt8));
  }
  const auto floats = torch::TensorOptions().dtype(torch::kFloat32);
  batch.obs.proprio = torch::empty({n, spec.proprio_dim}, floats);
  batch.next_obs.proprio = torch::empty({n, spec.proprio_dim}, floats);
  if (spec.max_tokens > 0) {
    batch.obs.tokens = torch::empty({n, spec.max_tokens}, kLongCpu);
    batch.next_obs.tokens = batch.obs.tokens;
  }
  batch.actions = torch::empty({n, spec.action_dim}, floats);
  batch.rewards = torch::empty({n}, floats);
  batch.terminals = torch::empty({n}, floats);
  return batch;
}

namespace {

// Whether `batch` has the layout allocate_pixel_batch(spec, n) gives (so that it can be reused).
bool has_layout(const PixelBatch& batch, const PixelReplaySpec& spec, int64_t n) {
  if (batch.size() != n || batch.obs.images.size() != spec.cameras.size() ||
      batch.next_obs.images.size() != spec.cameras.size())
    return false;
  for (size_t k = 0; k < spec.cameras.size(); ++k)
    for (const auto* images : {&batch.obs.images[k], &batch.next_obs.images[k]})
      if (!images->defined() || !images->is_cpu() || !images->is_contiguous() || images->scalar_type() != torch::kUInt8 ||
          !images->sizes().equals({n, spec.image_size, spec.image_size, spec.image_channels * spec.frame_stack}))
        return false;
  for (const auto* t : {&batch.obs.proprio, &batch.next_obs.proprio, &batch.actions, &batch.rewards, &batch.terminals})
    if (!t->defined() || !t->is_cpu() || !t->is_contiguous() || t->size(0) != n) return false;
  return batch.obs.proprio.size(1) == spec.proprio_dim && batch.actions.size(1) == spec.action_dim &&
         (spec.max_tokens == 0 || (batch.obs.tokens.defined() && batch.obs.tokens.is_cpu() &&
                                   batch.obs.tokens.is_contiguous() &&
                                   batch.obs.tokens.sizes().equals({n, spec.max_tokens})));
}

}  // namespace

void PixelTransitionStore::gather_into(const torch::Tensor& rows, PixelBatch& out, int64_t offset) const {
  const auto flat = rows.reshape({-1}).to(torch::kLong).cpu();
  const int64_t n = flat.numel();
  if (offset < 0 || offset + n > out.size() || !has_layout(out, spec_, out.size()))
    throw std::invalid_argument(fmt::format(
        "PixelTransitionStore::gather_into: rows [{}, {}) do not fit a batch of {} rows laid out by "
        "allocate_pixel_batch for this spec", offset, offset + n, out.size()));
  if (n == 0) return;
  if (!valid_.index_select(0, flat).all().item<bool>())
    throw std::logic_error("PixelTransitionStore::gather: a requested row starts no stored transition");
  torch::NoGradGuard no_grad;
  const auto next = next_row_.index_select(0, flat);
  auto into = [&](torch::Tensor& destination, const torch::Tensor& source, const torch::Tensor& index) {
    torch::Tensor view = destination.narrow(0, offset, n);
    torch::index_select_out(view, source, 0, index);
  };
  if (spec_.frame_stack == 1) {
    for (size_t k = 0; k < images_.size(); ++k) {
      into(out.obs.images[k], images_[k], flat);
      into(out.next_obs.images[k], images_[k], next);
    }
  } else {
    gather_stacked_images(flat, out, /*next=*/false, offset);
    gather_stacked_images(next, out, /*next=*/true, offset);
  }
  into(out.obs.proprio, proprio_, flat);
  into(out.next_obs.proprio, proprio_, next);
  if (spec_.max_tokens > 0) {
    into(out.obs.tokens, tokens_, flat);
    if (!out.next_obs.tokens.is_same(out.obs.tokens)) into(out.next_obs.tokens, tokens_, flat);
  }
  into(out.actions, actions_, flat);
  into(out.rewards, rewards_, flat);
  into(out.terminals, terminals_, flat);
}

PixelBatch PixelTransitionStore::gather(const torch::Tensor& rows) const {
  PixelBatch batch = allocate_pixel_batch(spec_, rows.numel());
  gather_into(rows, batch);
  return batch;
}

PixelTransitionStore make_pixel_demo_store(const PixelReplaySpec& spec, const std::vector<PixelDemo>& demos) {
  int64_t frames = 0;
  for (const auto& demo : demos) frames += (demo.actions.defined() ? demo.actions.size(0) : 0) + 1;
  PixelTransitionStore store(spec, std::max<int64_t>(frames, 2));
  for (const auto& demo : demos) store.add_episode(demo);
  return store;
}

// ---------------------------------------------------------------------------------------------
// FrameHistory

FrameHistory::FrameHistory(int64_t frames) : frames_(frames) {
  if (frames < 1) throw std::invalid_argument(fmt::format("frame history of {} frames: must be >= 1", frames));
}

models::PixelObservation FrameHistory::start(const models::PixelObservation& first) {
  recent_.assign(first.images.size(), {});
  for (size_t c = 0; c < first.images.size(); ++c) recent_[c].assign(static_cast<size_t>(frames_), first.images[c]);
  return stacked(first);
}

models::PixelObservation FrameHistory::push(const models::PixelObservation& next) {
  if (recent_.size() != next.images.size())
    throw std::logic_error(fmt::format("FrameHistory::push: {} camera images, the episode started with {}",
                                       next.images.size(), recent_.size()));
  for (size_t c = 0; c < recent_.size(); ++c) {
    recent_[c].erase(recent_[c].begin());
    recent_[c].push_back(next.images[c]);
  }
  return stacked(next);
}

models::PixelObservation FrameHistory::stacked(const models::PixelObservation& latest) const {
  if (frames_ == 1) return latest;
  models::PixelObservation out = latest;
  for (size_t c = 0; c < recent_.size(); ++c) out.images[c] = torch::cat(recent_[c], -1);
  return out;
}

// ---------------------------------------------------------------------------------------------
// PixelReplayBuffer

PixelReplayBuffer::PixelReplayBuffer(PixelReplaySpec spec, int64_t capacity_frames, double offline_ratio)
    : spec_(std::move(spec)), online_(spec_, capacity_frames), offline_ratio_(offline_ratio) {
  if (!(offline_ratio >= 0 && offline_ratio <= 1))
    throw std::invalid_argument(fmt::format("replay.offline_ratio = {} must be in [0, 1]", offline_ratio));
}

void PixelReplayBuffer::set_offline(const std::vector<PixelDemo>& demos) { offline_ = make_pixel_demo_store(spec_, demos); }

int64_t PixelReplayBuffer::offline_rows(int64_t batch_size) const {
  if (offline_.transitions() == 0) return 0;
  if (online_.transitions() == 0) return batch_size;
  return static_cast<int64_t>(std::llround(static_cast<double>(batch_size) * offline_ratio_));
}

PixelBatch PixelReplayBuffer::sample(int64_t batch_size, int64_t count, at::Generator& generator) const {
  PixelBatch out;
  sample_into(batch_size, count, generator, out);
  return out;
}

void PixelReplayBuffer::sample_into(int64_t batch_size, int64_t count, at::Generator& generator,
                                    PixelBatch& out) const {
  if (batch_size < 1 || count < 1)
    throw std::invalid_argument(fmt::format("pixel replay: batch_size {} and count {} must be >= 1", batch_size, count));
  if (offline_.transitions() == 0 && online_.transitions() == 0)
    throw std::runtime_error("pixel replay: cannot sample, both the demos and the online buffer are empty");
  const int64_t n_off = offline_rows(batch_size);
  const int64_t n_on = batch_size - n_off;
  if (!has_layout(out, spec_, count * batch_size)) out = allocate_pixel_batch(spec_, count * batch_size);
  // Draws for every minibatch at once ([count, n] rows per side), then each side's rows of
  // minibatch c are written straight into their slots: [c B, c B + n_off) offline, the rest online.
  auto draw = [&](const PixelTransitionStore& store, int64_t n) {
    const auto& rows = store.transition_rows();
    return rows.index_select(0, torch::randint(rows.size(0), {count * n}, generator, kLongCpu)).reshape({count, n});
  };
  const torch::Tensor off = n_off > 0 ? draw(offline_, n_off) : torch::Tensor();
  const torch::Tensor on = n_on > 0 ? draw(online_, n_on) : torch::Tensor();
  if (n_on == 0) return offline_.gather_into(off.reshape({-1}), out);
  if (n_off == 0) return online_.gather_into(on.reshape({-1}), out);
  for (int64_t c = 0; c < count; ++c) {
    offline_.gather_into(off[c], out, c * batch_size);
    online_.gather_into(on[c], out, c * batch_size + n_off);
  }
}

}  // namespace qwm
