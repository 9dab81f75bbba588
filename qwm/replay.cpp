#include "qwm/replay.h"

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

#include "envs/dataset/hdf5_dataset.h"
#include "envs/env.h"  // dense_rewards_of_states

namespace qwm {

Batch Batch::slice(int64_t start, int64_t length) const {
  return {obs.narrow(0, start, length),      actions.narrow(0, start, length),
          rewards.narrow(0, start, length),  next_obs.narrow(0, start, length),
          terminals.narrow(0, start, length), valid.defined() ? valid.narrow(0, start, length) : torch::Tensor()};
}

Batch Batch::cat(const std::vector<Batch>& parts) {
  auto joined = [&](torch::Tensor Batch::*member) {
    std::vector<torch::Tensor> tensors;
    for (const auto& p : parts) tensors.push_back(p.*member);
    return torch::cat(tensors);
  };
  const bool with_valid = !parts.empty() && parts[0].valid.defined();
  for (const auto& p : parts)
    if (p.valid.defined() != with_valid) throw std::invalid_argument("Batch::cat: some parts have valid rows marked, some not");
  return {joined(&Batch::obs),       joined(&Batch::actions), joined(&Batch::rewards), joined(&Batch::next_obs),
          joined(&Batch::terminals), with_valid ? joined(&Batch::valid) : torch::Tensor()};
}

Batch Batch::to(const torch::Device& device) const {
  if (obs.device() == device) return *this;
  return {obs.to(device),       actions.to(device), rewards.to(device), next_obs.to(device),
          terminals.to(device), valid.defined() ? valid.to(device) : torch::Tensor()};
}

// ---------------------------------------------------------------------------------------------
// Robomimic HDF5 (through envs/dataset, the one reader and writer of the layout)

namespace {

namespace dataset = envs::dataset;

// A low-dim array as float32 [N, cols], checked to have `rows` (> 0) rows.
torch::Tensor float_rows(const dataset::Array& array, int64_t rows, const std::string& where) {
  if (array.is_image()) throw std::runtime_error(fmt::format("{} is an image, not a low-dim key: drop it from replay.obs_keys", where));
  if (static_cast<int64_t>(array.rows()) != rows)
    throw std::runtime_error(fmt::format("{}: {} rows but actions has {}", where, array.rows(), rows));
  const int64_t cols = static_cast<int64_t>(array.row_size());
  if (array.f64.size() != static_cast<size_t>(rows) * static_cast<size_t>(cols))
    throw std::runtime_error(fmt::format("{}: shape {} does not match its {} values", where, array.shape_string(), array.f64.size()));
  return torch::tensor(array.f64, torch::kFloat64).reshape({rows, cols}).to(torch::kFloat32);
}

// One value per step (rewards, dones) as float32 [N].
torch::Tensor float_steps(const dataset::Array& array, int64_t rows, const std::string& where) {
  const auto values = float_rows(array, rows, where);
  if (values.size(1) != 1)
    throw std::runtime_error(fmt::format("{}: shape {} holds {} values per step, expected 1", where, array.shape_string(), values.size(1)));
  return values.reshape({rows});
}

dataset::Array float64_array(const torch::Tensor& tensor) {
  const auto t = tensor.to(torch::kFloat64).contiguous();
  std::vector<std::size_t> shape(t.sizes().begin(), t.sizes().end());
  return dataset::Array::float64(shape, std::vector<double>(t.data_ptr<double>(), t.data_ptr<double>() + t.numel()));
}

// next_obs of a demo without it: each step's next row is the following step's obs, the last step's
// its own (what robomimic's loader does; the last step is a terminal, so its next state is unused).
torch::Tensor next_step_rows(const torch::Tensor& obs) {
  return torch::cat({obs.narrow(0, 1, obs.size(0) - 1), obs.narrow(0, obs.size(0) - 1, 1)});
}

// rewards or dones of a demo without them: 1 at its last step, 0 before (a demo ends at success).
torch::Tensor last_step_flag(int64_t length) {
  auto flag = torch::zeros({length}, torch::kFloat32);
  flag[length - 1] = 1;
  return flag;
}

void say_derived(const std::string& path, bool next_obs, bool rewards, bool dones) {
  std::vector<std::string> said;
  if (next_obs) said.push_back("next_obs from the next step's obs (the last step's its own)");
  if (rewards) said.push_back("rewards 1 at each demo's last step, 0 before");
  if (dones) said.push_back("dones at each demo's last step");
  if (!said.empty())
    fmt::print(stderr, "note: '{}' lacks parts of some demos, derived: {} (docs/datasets.md)\n", path, fmt::join(said, "; "));
}

}  // namespace

DemoData load_robomimic_demos(const std::string& path, const std::string& filter_key,
                              const std::vector<std::string>& obs_keys) {
  if (obs_keys.empty()) throw std::runtime_error("replay.obs_keys is empty: name the observation keys");
  const dataset::DatasetReader reader(path);
  // Demos in index order (demo_2 before demo_10), restricted to the filter key's list.
  std::vector<std::string> names = reader.demo_names();
  if (!filter_key.empty()) {
    const auto listed = reader.filter(filter_key);
    const std::set<std::string> wanted(listed.begin(), listed.end());
    for (const auto& name : wanted)
      if (std::find(names.begin(), names.end(), name) == names.end())
        throw std::runtime_error(fmt::format("'{}': mask/{} lists '{}' but data/{} does not exist", path, filter_key, name, name));
    names.erase(std::remove_if(names.begin(), names.end(), [&](const std::string& n) { return !wanted.count(n); }), names.end());
  }
  if (names.empty())
    throw std::runtime_error(fmt::format("'{}' holds no demos{}", path, filter_key.empty() ? "" : " under mask/" + filter_key));

  DemoData data;
  std::vector<torch::Tensor> obs, next_obs, actions, rewards, terminals;
  int64_t row = 0;
  bool derived_next_obs = false, derived_rewards = false, derived_dones = false;
  for (const auto& name : names) {
    const std::string where = fmt::format("{}:data/{}", path, name);
    const auto action_array = reader.read_array(name, "actions");
    const int64_t length = static_cast<int64_t>(action_array.rows());
    if (length == 0) throw std::runtime_error(fmt::format("{} has no samples (its actions have no rows)", where));
    actions.push_back(float_rows(action_array, length, where + "/actions"));
    const auto info = reader.demo_info(name);
    auto group_rows = [&](const std::string& group) {
      std::vector<torch::Tensor> parts;
      for (const auto& key : obs_keys)
        parts.push_back(float_rows(reader.read_array(name, group + "/" + key), length, where + "/" + group + "/" + key));
      return torch::cat(parts, 1);
    };
    obs.push_back(group_rows("obs"));
    // Robomimic's --exclude-next-obs files and raw robosuite demos lack next_obs, rewards or
    // dones: derived as docs/datasets.md "Files without next_obs, rewards or dones" says.
    const bool has_next_obs = info.datasets.count("next_obs/" + obs_keys.front()) > 0;
    next_obs.push_back(has_next_obs ? group_rows("next_obs") : next_step_rows(obs.back()));
    // Every demo has the columns of the first one, and next_obs those of obs.
    if (obs.back().size(1) != next_obs.back().size(1) || obs.back().size(1) != obs.front().size(1) ||
        actions.back().size(1) != actions.front().size(1))
      throw std::runtime_error(fmt::format(
          "{}: obs/next_obs/actions have {}/{}/{} columns but data/{} has {}/{}/{}", where, obs.back().size(1),
          next_obs.back().size(1), actions.back().size(1), names.front(), obs.front().size(1),
          next_obs.front().size(1), actions.front().size(1)));
    const bool has_rewards = info.datasets.count("rewards") > 0, has_dones = info.datasets.count("dones") > 0;
    rewards.push_back(has_rewards ? float_steps(reader.read_array(name, "rewards"), length, where + "/rewards")
                                  : last_step_flag(length));
    terminals.push_back(has_dones ? (float_steps(reader.read_array(name, "dones"), length, where + "/dones") > 0.5).to(torch::kFloat32)
                                  : last_step_flag(length));
    derived_next_obs |= !has_next_obs;
    derived_rewards |= !has_rewards;
    derived_dones |= !has_dones;
    data.episode_starts.push_back(row);
    data.episode_lengths.push_back(length);
    data.demo_names.push_back(name);
    row += length;
  }
  data.transitions = {torch::cat(obs), torch::cat(actions), torch::cat(rewards), torch::cat(next_obs), torch::cat(terminals)};
  say_derived(path, derived_next_obs, derived_rewards, derived_dones);
  if (!torch::isfinite(data.transitions.obs).all().item<bool>() ||
      !torch::isfinite(data.transitions.actions).all().item<bool>() ||
      !torch::isfinite(data.transitions.next_obs).all().item<bool>())
    throw std::runtime_error(fmt::format("'{}' contains NaN or infinite observations/actions", path));
  return data;
}

void relabel_dense_rewards(DemoData& demos, const std::string& path, const std::string& task) {
  const dataset::DatasetReader reader(path);
  dataset::ReadOptions no_obs;
  no_obs.obs = no_obs.next_obs = false;
  auto rewards = demos.transitions.rewards.contiguous();
  float* reward = rewards.data_ptr<float>();
  for (size_t k = 0; k < demos.demo_names.size(); ++k) {
    const auto& name = demos.demo_names[k];
    const std::string where = fmt::format("{}:data/{}", path, name);
    const auto demo = reader.read_demo(name, no_obs);
    const int64_t length = demos.episode_lengths[k];
    if (demo.model_file.empty())
      throw std::runtime_error(fmt::format("{} has no model_file: train.dense_reward needs each demo's scene", where));
    if (static_cast<int64_t>(demo.states.rows()) != length)
      throw std::runtime_error(
          fmt::format("{}/states has {} rows, its actions {}: train.dense_reward needs one state per step", where,
                      demo.states.rows(), length));
    // The state after step t is row t + 1; the last step is scored at its own start (see above).
    const auto& states = demo.states.f64;
    const auto width = static_cast<std::ptrdiff_t>(demo.states.row_size());
    std::vector<double> arrived(states.begin() + width, states.end());
    arrived.insert(arrived.end(), states.end() - width, states.end());
    std::vector<double> dense;
    try {
      dense = envs::dense_rewards_of_states(task, demo.model_file, arrived.data(), static_cast<std::size_t>(length),
                                            static_cast<std::size_t>(width));
    } catch (const std::exception& e) {
      throw std::runtime_error(fmt::format("{}: {}", where, e.what()));
    }
    float* row = reward + demos.episode_starts[k];
    const bool succeeded = row[length - 1] >= 1.0f;
    for (int64_t t = 0; t < length; ++t) row[t] = static_cast<float>(dense[t]);
    if (succeeded) row[length - 1] = 1.0f;
  }
  demos.transitions.rewards = rewards;
  demos.transitions.terminals = torch::zeros_like(demos.transitions.terminals);
}

void save_robomimic_demos(const std::string& path, const DemoData& demos, const std::string& obs_key,
                          const std::vector<std::pair<std::string, std::vector<std::string>>>& filters) {
  dataset::DatasetWriter writer(path, "{}");
  for (size_t e = 0; e < demos.episode_starts.size(); ++e) {
    const Batch rows = demos.transitions.slice(demos.episode_starts[e], demos.episode_lengths[e]);
    dataset::Demo demo;
    demo.name = e < demos.demo_names.size() ? demos.demo_names[e] : fmt::format("demo_{}", e);
    demo.states = float64_array(rows.obs);  // a toy's simulator state is its observation
    demo.actions = float64_array(rows.actions);
    demo.obs[obs_key] = float64_array(rows.obs);
    demo.next_obs[obs_key] = float64_array(rows.next_obs);
    const auto rewards = rows.rewards.to(torch::kFloat64).contiguous();
    demo.rewards.assign(rewards.data_ptr<double>(), rewards.data_ptr<double>() + rewards.numel());
    const auto dones = rows.terminals.to(torch::kLong).contiguous();
    demo.dones.assign(dones.data_ptr<int64_t>(), dones.data_ptr<int64_t>() + dones.numel());
    writer.write_demo(demo);
  }
  for (const auto& [key, names] : filters) writer.write_filter_key(key, names);
  writer.commit();
}

// ---------------------------------------------------------------------------------------------
// TransitionStore

TransitionStore::TransitionStore(int64_t capacity, int64_t state_dim, int64_t action_dim, torch::Device device)
    : capacity_(capacity), state_dim_(state_dim), action_dim_(action_dim), device_(device) {
  if (capacity < 1 || state_dim < 1 || action_dim < 1)
    throw std::invalid_argument(fmt::format(
        "replay: capacity {}, state_dim {}, action_dim {} must all be >= 1", capacity, state_dim, action_dim));
  const auto f = torch::TensorOptions().dtype(torch::kFloat32).device(device);
  obs_ = torch::zeros({capacity, state_dim}, f);
  actions_ = torch::zeros({capacity, action_dim}, f);
  rewards_ = torch::zeros({capacity}, f);
  next_obs_ = torch::zeros({capacity, state_dim}, f);
  terminals_ = torch::zeros({capacity}, f);
  successor_offset_ = torch::zeros({capacity}, torch::kLong);
}

void TransitionStore::add(const torch::Tensor& obs, const torch::Tensor& action, double reward,
                          const torch::Tensor& next_obs, bool terminal, EpisodeLink link) {
  if (capacity_ == 0) throw std::logic_error("TransitionStore::add on an empty store");
  torch::NoGradGuard no_grad;
  auto* offsets = successor_offset_.data_ptr<int64_t>();
  offsets[next_] = 0;
  if (link.stream >= 0) {
    if (static_cast<size_t>(link.stream) >= open_row_.size()) open_row_.resize(static_cast<size_t>(link.stream) + 1, -1);
    auto& open = open_row_[static_cast<size_t>(link.stream)];
    // The stream's open row, if this add does not overwrite it: insertion number n sits at
    // next_ - (insertions_ - n) in ring order, and the add overwrites the oldest row when full.
    const int64_t oldest_kept = insertions_ + 1 - std::min(size_ + 1, capacity_);
    if (open >= oldest_kept) offsets[((next_ - (insertions_ - open)) % capacity_ + capacity_) % capacity_] = insertions_ - open;
    open = link.last ? -1 : insertions_;
  }
  obs_[next_].copy_(obs.reshape({state_dim_}));
  actions_[next_].copy_(action.reshape({action_dim_}));
  rewards_[next_].fill_(reward);
  next_obs_[next_].copy_(next_obs.reshape({state_dim_}));
  terminals_[next_].fill_(terminal ? 1.0 : 0.0);
  next_ = (next_ + 1) % capacity_;
  size_ = std::min(size_ + 1, capacity_);
  ++insertions_;
}

void TransitionStore::end_episode(int stream) {
  if (stream >= 0 && static_cast<size_t>(stream) < open_row_.size()) open_row_[static_cast<size_t>(stream)] = -1;
}

void TransitionStore::add_batch(const Batch& batch, const std::vector<int64_t>& episode_lengths) {
  torch::NoGradGuard no_grad;
  const int64_t n = batch.size();
  if (n > capacity_)
    throw std::invalid_argument(fmt::format("replay: {} transitions exceed the capacity {}", n, capacity_));
  if (batch.obs.size(1) != state_dim_ || batch.actions.size(1) != action_dim_)
    throw std::invalid_argument(fmt::format(
        "replay: transitions have state/action dims {}/{} but the buffer expects {}/{} (does "
        "replay.obs_keys match the task?)",
        batch.obs.size(1), batch.actions.size(1), state_dim_, action_dim_));
  // Positions next_, next_+1, ... wrapping around.
  const auto index = (torch::arange(n, torch::kLong) + next_).remainder(capacity_).to(device_);
  obs_.index_copy_(0, index, batch.obs.to(device_, torch::kFloat32));
  actions_.index_copy_(0, index, batch.actions.to(device_, torch::kFloat32));
  rewards_.index_copy_(0, index, batch.rewards.to(device_, torch::kFloat32).reshape({n}));
  next_obs_.index_copy_(0, index, batch.next_obs.to(device_, torch::kFloat32));
  terminals_.index_copy_(0, index, batch.terminals.to(device_, torch::kFloat32).reshape({n}));
  auto offsets = torch::zeros({n}, torch::kLong);  // each step of an episode to the next one
  int64_t row = 0;
  for (int64_t length : episode_lengths) {
    if (length < 1 || row + length > n) break;
    offsets.narrow(0, row, length - 1).fill_(1);
    row += length;
  }
  if (!episode_lengths.empty() && row != n)
    throw std::invalid_argument(fmt::format("replay: episode lengths do not add up to the {} transitions", n));
  successor_offset_.index_copy_(0, index.cpu(), offsets);
  next_ = (next_ + n) % capacity_;
  size_ = std::min(size_ + n, capacity_);
  insertions_ += n;
}

Batch TransitionStore::gather(const torch::Tensor& index) const {
  const auto flat = index.reshape({-1}).to(device_);
  return {obs_.index_select(0, flat), actions_.index_select(0, flat),
          rewards_.index_select(0, flat), next_obs_.index_select(0, flat),
          terminals_.index_select(0, flat)};
}

torch::Tensor TransitionStore::window_rows(int64_t count, int64_t length, at::Generator& generator) const {
  if (count < 1 || length < 1) throw std::invalid_argument("replay: windows need count >= 1 and length >= 1");
  const int64_t oldest = size_ < capacity_ ? 0 : next_;
  const auto kLong = torch::TensorOptions().dtype(torch::kLong);
  // Uniform rows, keeping those from which length - 1 links lead on: uniform among the starts.
  std::vector<torch::Tensor> kept;
  int64_t found = 0;
  for (int attempt = 0; attempt < 64 && found < count && size_ > 0; ++attempt) {
    std::vector<torch::Tensor> steps{(torch::randint(size_, {2 * count}, generator, kLong) + oldest).remainder(capacity_)};
    auto valid = torch::ones({2 * count}, torch::kBool);
    for (int64_t t = 1; t < length; ++t) {
      const auto offset = successor_offset_.index_select(0, steps.back());
      valid &= offset.gt(0);
      steps.push_back((steps.back() + offset).remainder(capacity_));
    }
    const auto chosen = valid.nonzero().reshape({-1});
    kept.push_back(torch::stack(steps).index_select(1, chosen));
    found += chosen.numel();
  }
  if (found < count)
    throw std::runtime_error(fmt::format("replay: too few of the {} stored transitions start {} consecutive steps of "
                                         "one episode",
                                         size_, length));
  return torch::cat(kept, 1).narrow(1, 0, count);
}

torch::Tensor TransitionStore::padded_window_rows(int64_t count, int64_t length, at::Generator& generator,
                                                 torch::Tensor& valid) const {
  if (count < 1 || length < 1) throw std::invalid_argument("replay: windows need count >= 1 and length >= 1");
  if (size_ == 0) throw std::runtime_error("replay: no stored transition to start a window at");
  const int64_t oldest = size_ < capacity_ ? 0 : next_;
  std::vector<torch::Tensor> steps{(torch::randint(size_, {count}, generator, torch::TensorOptions().dtype(torch::kLong)) + oldest)
                                       .remainder(capacity_)};
  std::vector<torch::Tensor> live{torch::ones({count}, torch::kBool)};
  for (int64_t t = 1; t < length; ++t) {
    const auto offset = successor_offset_.index_select(0, steps.back());
    const auto on = live.back() & offset.gt(0);
    steps.push_back(torch::where(on, (steps.back() + offset).remainder(capacity_), steps.back()));
    live.push_back(on);
  }
  valid = torch::stack(live);
  return torch::stack(steps);
}

Batch TransitionStore::contents() const {
  const int64_t oldest = size_ < capacity_ ? 0 : next_;
  return gather((torch::arange(size_, torch::kLong) + oldest).remainder(std::max<int64_t>(capacity_, 1)));
}

void TransitionStore::save(torch::serialize::OutputArchive& archive, const std::string& prefix) const {
  const Batch rows = contents();
  archive.write(prefix + "meta", torch::tensor({capacity_, state_dim_, action_dim_, size_, insertions_}, torch::kLong));
  if (size_ > 0) {
    archive.write(prefix + "obs", rows.obs.cpu());
    archive.write(prefix + "actions", rows.actions.cpu());
    archive.write(prefix + "rewards", rows.rewards.cpu());
    archive.write(prefix + "next_obs", rows.next_obs.cpu());
    archive.write(prefix + "terminals", rows.terminals.cpu());
    const int64_t oldest = size_ < capacity_ ? 0 : next_;
    archive.write(prefix + "successor_offsets",
                  successor_offset_.index_select(0, (torch::arange(size_, torch::kLong) + oldest).remainder(capacity_)));
  }
}

void TransitionStore::load(torch::serialize::InputArchive& archive, const std::string& prefix) {
  torch::Tensor meta;
  archive.read(prefix + "meta", meta);
  if (meta.numel() != 5) throw std::runtime_error("replay checkpoint: bad metadata");
  const auto m = meta.accessor<int64_t, 1>();
  if (m[1] != state_dim_ || m[2] != action_dim_)
    throw std::runtime_error(fmt::format(
        "replay checkpoint holds state/action dims {}/{} but this run has {}/{}", m[1], m[2], state_dim_, action_dim_));
  const int64_t saved_insertions = m[4];
  *this = TransitionStore(capacity_, state_dim_, action_dim_, device_);
  if (m[3] > 0) {
    Batch rows;
    archive.read(prefix + "obs", rows.obs);
    archive.read(prefix + "actions", rows.actions);
    archive.read(prefix + "rewards", rows.rewards);
    archive.read(prefix + "next_obs", rows.next_obs);
    archive.read(prefix + "terminals", rows.terminals);
    // A smaller capacity keeps the newest rows, and with them every kept row's successor.
    const int64_t keep = std::min(rows.size(), capacity_);
    add_batch(rows.slice(rows.size() - keep, keep));
    torch::Tensor offsets;  // absent from checkpoints older than the links: no windows from those rows
    if (archive.try_read(prefix + "successor_offsets", offsets) && offsets.numel() == rows.size())
      successor_offset_.narrow(0, 0, keep).copy_(offsets.narrow(0, rows.size() - keep, keep));
  }
  insertions_ = saved_insertions;
}

// ---------------------------------------------------------------------------------------------
// ReplayBuffer

namespace {

// `groups` groups of rows from each side, [groups, a_rows] and [groups, b_rows] flattened, as
// groups of a_rows + b_rows rows: each minibatch (or time step of the windows) holds its offline
// rows, then its online rows.
Batch interleave(const Batch& a, const Batch& b, int64_t groups) {
  const int64_t a_rows = a.size() / groups, b_rows = b.size() / groups;
  auto join = [&](const torch::Tensor& x, const torch::Tensor& y) {
    auto shape_x = x.sizes().vec(), shape_y = y.sizes().vec();
    shape_x[0] = groups;
    shape_x.insert(shape_x.begin() + 1, a_rows);
    shape_y[0] = groups;
    shape_y.insert(shape_y.begin() + 1, b_rows);
    return torch::cat({x.reshape(shape_x), y.reshape(shape_y)}, 1).flatten(0, 1);
  };
  return {join(a.obs, b.obs),
          join(a.actions, b.actions),
          join(a.rewards, b.rewards),
          join(a.next_obs, b.next_obs),
          join(a.terminals, b.terminals),
          a.valid.defined() ? join(a.valid, b.valid) : torch::Tensor()};
}

// Each of `groups` groups of batch_size rows: n_off offline rows first, then online ones, as
// `draw(store, rows)` gives them (gathered from row indices [groups, rows], or [rows, groups] for
// windows).
template <typename Draw>
Batch sample_split(const TransitionStore& offline, const TransitionStore& online, int64_t n_off, int64_t batch_size,
                   int64_t groups, Draw draw) {
  if (offline.size() == 0 && online.size() == 0)
    throw std::runtime_error("replay: cannot sample, both the demos and the online buffer are empty");
  const int64_t n_on = batch_size - n_off;
  std::vector<Batch> parts;
  if (n_off > 0) parts.push_back(draw(offline, n_off));
  if (n_on > 0) parts.push_back(draw(online, n_on));
  if (parts.size() == 1) return parts[0];
  return interleave(parts[0], parts[1], groups);
}

}  // namespace

ReplayBuffer::ReplayBuffer(int64_t capacity, int64_t state_dim, int64_t action_dim, double offline_ratio,
                           torch::Device device)
    : online_(capacity, state_dim, action_dim, device), offline_ratio_(offline_ratio), device_(device) {
  if (!(offline_ratio >= 0 && offline_ratio <= 1))
    throw std::invalid_argument(fmt::format("replay.offline_ratio = {} must be in [0, 1]", offline_ratio));
}

void ReplayBuffer::set_offline(const Batch& demos, const std::vector<int64_t>& episode_lengths) {
  offline_ = TransitionStore(std::max<int64_t>(demos.size(), 1), online_.state_dim(), online_.action_dim(), device_);
  if (demos.size() > 0) offline_.add_batch(demos, episode_lengths);
}

int64_t ReplayBuffer::offline_rows(int64_t batch_size) const {
  if (offline_.size() == 0) return 0;
  if (online_.size() == 0) return batch_size;
  return static_cast<int64_t>(std::llround(static_cast<double>(batch_size) * offline_ratio_));
}

Batch ReplayBuffer::sample(int64_t batch_size, int64_t count, at::Generator& generator) const {
  auto uniform = [&](const TransitionStore& store, int64_t rows) {
    return store.gather(torch::randint(store.size(), {count, rows}, generator, torch::TensorOptions().dtype(torch::kLong)));
  };
  return sample_split(offline_, online_, offline_rows(batch_size), batch_size, count, uniform);
}

Batch ReplayBuffer::sample_windows(int64_t batch_size, int64_t length, at::Generator& generator) const {
  auto windows = [&](const TransitionStore& store, int64_t rows) { return store.gather(store.window_rows(rows, length, generator)); };
  return sample_split(offline_, online_, offline_rows(batch_size), batch_size, length, windows);
}

Batch ReplayBuffer::sample_padded_windows(int64_t batch_size, int64_t length, at::Generator& generator) const {
  auto windows = [&](const TransitionStore& store, int64_t rows) {
    torch::Tensor valid;
    auto batch = store.gather(store.padded_window_rows(rows, length, generator, valid));
    batch.valid = valid.reshape({-1}).to(batch.obs.device());
    return batch;
  };
  return sample_split(offline_, online_, offline_rows(batch_size), batch_size, length, windows);
}

void ReplayBuffer::save(torch::serialize::OutputArchive& archive) const { online_.save(archive, "replay/online/"); }

void ReplayBuffer::load(torch::serialize::InputArchive& archive) { online_.load(archive, "replay/online/"); }

}  // namespace qwm
