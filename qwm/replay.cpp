#include "qwm/replay.h"

#include <H5Cpp.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

namespace qwm {

Batch Batch::slice(int64_t start, int64_t length) const {
  return {obs.narrow(0, start, length), actions.narrow(0, start, length),
          rewards.narrow(0, start, length), next_obs.narrow(0, start, length),
          terminals.narrow(0, start, length)};
}

Batch Batch::to(const torch::Device& device) const {
  if (obs.device() == device) return *this;
  return {obs.to(device), actions.to(device), rewards.to(device), next_obs.to(device),
          terminals.to(device)};
}

// ---------------------------------------------------------------------------------------------
// Robomimic HDF5

namespace {

struct Matrix {
  std::vector<double> values;
  int64_t rows = 0, cols = 0;
};

bool has_link(const H5::Group& group, const std::string& name) {
  return H5Lexists(group.getId(), name.c_str(), H5P_DEFAULT) > 0;
}

// A 1-D or 2-D numeric dataset as doubles (HDF5 converts from its stored type).
Matrix read_matrix(const H5::Group& group, const std::string& name, const std::string& where) {
  if (!has_link(group, name)) throw std::runtime_error(fmt::format("{}: missing dataset '{}'", where, name));
  H5::DataSet dataset = group.openDataSet(name);
  H5::DataSpace space = dataset.getSpace();
  const int rank = space.getSimpleExtentNdims();
  if (rank < 1 || rank > 2)
    throw std::runtime_error(fmt::format("{}/{}: expected a 1-D or 2-D dataset, found rank {}", where, name, rank));
  hsize_t dims[2] = {0, 1};
  space.getSimpleExtentDims(dims);
  Matrix m;
  m.rows = static_cast<int64_t>(dims[0]);
  m.cols = rank == 2 ? static_cast<int64_t>(dims[1]) : 1;
  m.values.resize(static_cast<size_t>(m.rows * m.cols));
  if (!m.values.empty()) dataset.read(m.values.data(), H5::PredType::NATIVE_DOUBLE);
  return m;
}

std::vector<std::string> read_strings(const H5::DataSet& dataset) {
  H5::DataSpace space = dataset.getSpace();
  hsize_t count = 0;
  if (space.getSimpleExtentNdims() == 1) space.getSimpleExtentDims(&count);
  std::vector<std::string> out;
  H5::DataType type = dataset.getDataType();
  if (type.getClass() != H5T_STRING) throw std::runtime_error("is not a string dataset");
  H5::StrType str_type = dataset.getStrType();
  if (str_type.isVariableStr()) {
    std::vector<char*> raw(count);
    dataset.read(raw.data(), str_type);
    for (char* s : raw) out.emplace_back(s ? s : "");
    H5Dvlen_reclaim(str_type.getId(), space.getId(), H5P_DEFAULT, raw.data());
  } else {
    const size_t width = str_type.getSize();
    std::vector<char> raw(count * width);
    dataset.read(raw.data(), str_type);
    for (hsize_t i = 0; i < count; ++i) {
      std::string s(raw.data() + i * width, width);
      s.erase(std::find(s.begin(), s.end(), '\0'), s.end());
      out.push_back(s);
    }
  }
  return out;
}

int64_t demo_number(const std::string& name) {
  const auto underscore = name.rfind('_');
  try {
    return underscore == std::string::npos ? -1 : std::stoll(name.substr(underscore + 1));
  } catch (...) {
    return -1;
  }
}

torch::Tensor as_tensor(const Matrix& m) {
  return torch::tensor(m.values, torch::kFloat64).reshape({m.rows, m.cols}).to(torch::kFloat32);
}

}  // namespace

DemoData load_robomimic_demos(const std::string& path, const std::string& filter_key,
                              const std::vector<std::string>& obs_keys) {
  if (obs_keys.empty()) throw std::runtime_error("replay.obs_keys is empty: name the observation keys");
  H5::Exception::dontPrint();
  DemoData data;
  try {
    H5::H5File file(path, H5F_ACC_RDONLY);
    if (!has_link(file, "data"))
      throw std::runtime_error(fmt::format("'{}' has no 'data' group: not a Robomimic demo file", path));
    H5::Group root = file.openGroup("data");
    std::vector<std::string> names;
    if (filter_key.empty()) {
      for (hsize_t i = 0; i < root.getNumObjs(); ++i) names.push_back(root.getObjnameByIdx(i));
    } else {
      if (!has_link(file, "mask") || !has_link(file.openGroup("mask"), filter_key)) {
        std::vector<std::string> keys;
        if (has_link(file, "mask")) {
          H5::Group mask = file.openGroup("mask");
          for (hsize_t i = 0; i < mask.getNumObjs(); ++i) keys.push_back(mask.getObjnameByIdx(i));
        }
        std::string list;
        for (const auto& k : keys) list += (list.empty() ? "" : ", ") + k;
        throw std::runtime_error(fmt::format("'{}' has no filter key mask/{} (available: {})", path,
                                             filter_key, list.empty() ? "none" : list));
      }
      names = read_strings(file.openGroup("mask").openDataSet(filter_key));
    }
    std::sort(names.begin(), names.end(), [](const std::string& a, const std::string& b) {
      return demo_number(a) != demo_number(b) ? demo_number(a) < demo_number(b) : a < b;
    });
    if (names.empty()) throw std::runtime_error(fmt::format("'{}' holds no demos", path));

    std::vector<torch::Tensor> obs, next_obs, actions, rewards, terminals;
    int64_t row = 0;
    for (const auto& name : names) {
      if (!has_link(root, name))
        throw std::runtime_error(fmt::format("'{}': filter lists '{}' but data/{} does not exist", path, name, name));
      H5::Group demo = root.openGroup(name);
      const std::string where = fmt::format("{}:data/{}", path, name);
      const Matrix a = read_matrix(demo, "actions", where);
      const int64_t length = a.rows;
      auto read_obs = [&](const std::string& group_name) {
        if (!has_link(demo, group_name))
          throw std::runtime_error(fmt::format("{}: missing group '{}'", where, group_name));
        H5::Group group = demo.openGroup(group_name);
        std::vector<torch::Tensor> parts;
        for (const auto& key : obs_keys) {
          const Matrix m = read_matrix(group, key, where + "/" + group_name);
          if (m.rows != length)
            throw std::runtime_error(fmt::format("{}/{}/{}: {} rows but actions has {}", where,
                                                 group_name, key, m.rows, length));
          parts.push_back(as_tensor(m));
        }
        return torch::cat(parts, 1);
      };
      obs.push_back(read_obs("obs"));
      next_obs.push_back(read_obs("next_obs"));
      actions.push_back(as_tensor(a));
      const Matrix r = read_matrix(demo, "rewards", where);
      const Matrix d = read_matrix(demo, "dones", where);
      if (r.rows != length || d.rows != length)
        throw std::runtime_error(fmt::format("{}: rewards/dones lengths differ from actions ({})", where, length));
      rewards.push_back(as_tensor(r).reshape({length}));
      terminals.push_back((as_tensor(d).reshape({length}) > 0.5).to(torch::kFloat32));
      data.episode_starts.push_back(row);
      data.episode_lengths.push_back(length);
      data.demo_names.push_back(name);
      row += length;
    }
    data.transitions = {torch::cat(obs), torch::cat(actions), torch::cat(rewards),
                        torch::cat(next_obs), torch::cat(terminals)};
  } catch (const H5::Exception& e) {
    throw std::runtime_error(fmt::format("cannot read demos from '{}': {} ({})", path,
                                         e.getDetailMsg(), e.getFuncName()));
  }
  if (!torch::isfinite(data.transitions.obs).all().item<bool>() ||
      !torch::isfinite(data.transitions.actions).all().item<bool>() ||
      !torch::isfinite(data.transitions.next_obs).all().item<bool>())
    throw std::runtime_error(fmt::format("'{}' contains NaN or infinite observations/actions", path));
  return data;
}

namespace {
void write_matrix(H5::Group& group, const std::string& name, const torch::Tensor& tensor) {
  const auto t = tensor.to(torch::kFloat64).contiguous();
  std::vector<hsize_t> dims;
  for (auto d : t.sizes()) dims.push_back(static_cast<hsize_t>(d));
  H5::DataSpace space(static_cast<int>(dims.size()), dims.data());
  auto dataset = group.createDataSet(name, H5::PredType::NATIVE_DOUBLE, space);
  dataset.write(t.data_ptr<double>(), H5::PredType::NATIVE_DOUBLE);
}
}  // namespace

void save_robomimic_demos(const std::string& path, const DemoData& demos, const std::string& obs_key,
                          const std::vector<std::pair<std::string, std::vector<std::string>>>& filters) {
  H5::Exception::dontPrint();
  try {
    H5::H5File file(path, H5F_ACC_TRUNC);
    H5::Group root = file.createGroup("data");
    for (size_t e = 0; e < demos.episode_starts.size(); ++e) {
      const Batch rows = demos.transitions.slice(demos.episode_starts[e], demos.episode_lengths[e]);
      const std::string name = e < demos.demo_names.size() ? demos.demo_names[e] : fmt::format("demo_{}", e);
      H5::Group demo = root.createGroup(name);
      H5::Group obs = demo.createGroup("obs");
      H5::Group next_obs = demo.createGroup("next_obs");
      write_matrix(obs, obs_key, rows.obs);
      write_matrix(next_obs, obs_key, rows.next_obs);
      write_matrix(demo, "actions", rows.actions);
      write_matrix(demo, "rewards", rows.rewards);
      write_matrix(demo, "dones", rows.terminals);
    }
    if (!filters.empty()) {
      H5::Group mask = file.createGroup("mask");
      for (const auto& [key, names] : filters) {
        size_t width = 1;
        for (const auto& n : names) width = std::max(width, n.size());
        std::vector<char> raw(names.size() * width, '\0');
        for (size_t i = 0; i < names.size(); ++i) std::copy(names[i].begin(), names[i].end(), raw.begin() + i * width);
        H5::StrType type(H5::PredType::C_S1, width);
        hsize_t count = names.size();
        H5::DataSpace space(1, &count);
        mask.createDataSet(key, type, space).write(raw.data(), type);
      }
    }
  } catch (const H5::Exception& e) {
    throw std::runtime_error(fmt::format("cannot write demos to '{}': {}", path, e.getDetailMsg()));
  }
}

// ---------------------------------------------------------------------------------------------
// TransitionStore

TransitionStore::TransitionStore(int64_t capacity, int64_t state_dim, int64_t action_dim)
    : capacity_(capacity), state_dim_(state_dim), action_dim_(action_dim) {
  if (capacity < 1 || state_dim < 1 || action_dim < 1)
    throw std::invalid_argument(fmt::format(
        "replay: capacity {}, state_dim {}, action_dim {} must all be >= 1", capacity, state_dim, action_dim));
  const auto f = torch::TensorOptions().dtype(torch::kFloat32);
  obs_ = torch::zeros({capacity, state_dim}, f);
  actions_ = torch::zeros({capacity, action_dim}, f);
  rewards_ = torch::zeros({capacity}, f);
  next_obs_ = torch::zeros({capacity, state_dim}, f);
  terminals_ = torch::zeros({capacity}, f);
}

void TransitionStore::add(const torch::Tensor& obs, const torch::Tensor& action, double reward,
                          const torch::Tensor& next_obs, bool terminal) {
  if (capacity_ == 0) throw std::logic_error("TransitionStore::add on an empty store");
  torch::NoGradGuard no_grad;
  obs_[next_].copy_(obs.reshape({state_dim_}));
  actions_[next_].copy_(action.reshape({action_dim_}));
  rewards_[next_].fill_(reward);
  next_obs_[next_].copy_(next_obs.reshape({state_dim_}));
  terminals_[next_].fill_(terminal ? 1.0 : 0.0);
  next_ = (next_ + 1) % capacity_;
  size_ = std::min(size_ + 1, capacity_);
  ++insertions_;
}

void TransitionStore::add_batch(const Batch& batch) {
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
  const auto index = (torch::arange(n, torch::kLong) + next_).remainder(capacity_);
  obs_.index_copy_(0, index, batch.obs.to(torch::kFloat32).cpu());
  actions_.index_copy_(0, index, batch.actions.to(torch::kFloat32).cpu());
  rewards_.index_copy_(0, index, batch.rewards.to(torch::kFloat32).cpu().reshape({n}));
  next_obs_.index_copy_(0, index, batch.next_obs.to(torch::kFloat32).cpu());
  terminals_.index_copy_(0, index, batch.terminals.to(torch::kFloat32).cpu().reshape({n}));
  next_ = (next_ + n) % capacity_;
  size_ = std::min(size_ + n, capacity_);
  insertions_ += n;
}

Batch TransitionStore::gather(const torch::Tensor& index) const {
  const auto flat = index.reshape({-1});
  return {obs_.index_select(0, flat), actions_.index_select(0, flat),
          rewards_.index_select(0, flat), next_obs_.index_select(0, flat),
          terminals_.index_select(0, flat)};
}

Batch TransitionStore::contents() const {
  const int64_t oldest = size_ < capacity_ ? 0 : next_;
  return gather((torch::arange(size_, torch::kLong) + oldest).remainder(std::max<int64_t>(capacity_, 1)));
}

void TransitionStore::save(torch::serialize::OutputArchive& archive, const std::string& prefix) const {
  const Batch rows = contents();
  archive.write(prefix + "meta", torch::tensor({capacity_, state_dim_, action_dim_, size_, insertions_}, torch::kLong));
  if (size_ > 0) {
    archive.write(prefix + "obs", rows.obs);
    archive.write(prefix + "actions", rows.actions);
    archive.write(prefix + "rewards", rows.rewards);
    archive.write(prefix + "next_obs", rows.next_obs);
    archive.write(prefix + "terminals", rows.terminals);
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
  *this = TransitionStore(capacity_, state_dim_, action_dim_);
  if (m[3] > 0) {
    Batch rows;
    archive.read(prefix + "obs", rows.obs);
    archive.read(prefix + "actions", rows.actions);
    archive.read(prefix + "rewards", rows.rewards);
    archive.read(prefix + "next_obs", rows.next_obs);
    archive.read(prefix + "terminals", rows.terminals);
    // A smaller capacity keeps the newest rows.
    const int64_t keep = std::min(rows.size(), capacity_);
    add_batch(rows.slice(rows.size() - keep, keep));
  }
  insertions_ = saved_insertions;
}

// ---------------------------------------------------------------------------------------------
// ReplayBuffer

ReplayBuffer::ReplayBuffer(int64_t capacity, int64_t state_dim, int64_t action_dim, double offline_ratio)
    : online_(capacity, state_dim, action_dim), offline_ratio_(offline_ratio) {
  if (!(offline_ratio >= 0 && offline_ratio <= 1))
    throw std::invalid_argument(fmt::format("replay.offline_ratio = {} must be in [0, 1]", offline_ratio));
}

void ReplayBuffer::set_offline(const Batch& demos) {
  offline_ = TransitionStore(std::max<int64_t>(demos.size(), 1), online_.state_dim(), online_.action_dim());
  if (demos.size() > 0) offline_.add_batch(demos);
}

int64_t ReplayBuffer::offline_rows(int64_t batch_size) const {
  if (offline_.size() == 0) return 0;
  if (online_.size() == 0) return batch_size;
  return static_cast<int64_t>(std::llround(static_cast<double>(batch_size) * offline_ratio_));
}

Batch ReplayBuffer::sample(int64_t batch_size, int64_t count, at::Generator& generator) const {
  if (offline_.size() == 0 && online_.size() == 0)
    throw std::runtime_error("replay: cannot sample, both the demos and the online buffer are empty");
  const int64_t n_off = offline_rows(batch_size);
  const int64_t n_on = batch_size - n_off;
  std::vector<Batch> parts;
  if (n_off > 0)
    parts.push_back(offline_.gather(torch::randint(offline_.size(), {count, n_off}, generator,
                                                   torch::TensorOptions().dtype(torch::kLong))));
  if (n_on > 0)
    parts.push_back(online_.gather(torch::randint(online_.size(), {count, n_on}, generator,
                                                  torch::TensorOptions().dtype(torch::kLong))));
  if (parts.size() == 1) return parts[0];
  // Interleave per minibatch: [count, n_off] ++ [count, n_on] along dim 1, then flatten.
  auto join = [&](const torch::Tensor& a, const torch::Tensor& b) {
    auto shape_a = a.sizes().vec(), shape_b = b.sizes().vec();
    shape_a[0] = count; shape_a.insert(shape_a.begin() + 1, n_off);
    shape_b[0] = count; shape_b.insert(shape_b.begin() + 1, n_on);
    auto joined = torch::cat({a.reshape(shape_a), b.reshape(shape_b)}, 1);
    return joined.flatten(0, 1);
  };
  const Batch& off = parts[0];
  const Batch& on = parts[1];
  return {join(off.obs, on.obs), join(off.actions, on.actions), join(off.rewards, on.rewards),
          join(off.next_obs, on.next_obs), join(off.terminals, on.terminals)};
}

void ReplayBuffer::save(torch::serialize::OutputArchive& archive) const { online_.save(archive, "replay/online/"); }

void ReplayBuffer::load(torch::serialize::InputArchive& archive) { online_.load(archive, "replay/online/"); }

}  // namespace qwm
