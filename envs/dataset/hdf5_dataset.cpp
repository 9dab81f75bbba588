#include "envs/dataset/hdf5_dataset.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <numeric>
#include <random>
#include <sstream>
#include <stdexcept>

#include "envs/dataset/hdf5_util.h"

namespace qwm::envs::dataset {

using namespace detail;

// ---- Array ---------------------------------------------------------------------------------

Array Array::float64(std::vector<std::size_t> shape, std::vector<double> values) {
  Array a;
  a.type = Type::Float64;
  a.shape = std::move(shape);
  a.f64 = std::move(values);
  return a;
}

Array Array::uint8(std::vector<std::size_t> shape, std::vector<std::uint8_t> values) {
  Array a;
  a.type = Type::UInt8;
  a.shape = std::move(shape);
  a.u8 = std::move(values);
  return a;
}

std::size_t Array::element_count() const {
  if (shape.empty()) return 0;
  return std::accumulate(shape.begin(), shape.end(), std::size_t{1}, std::multiplies<>());
}

std::size_t Array::row_size() const {
  if (shape.empty() || shape[0] == 0) return 0;
  return element_count() / shape[0];
}

std::vector<double> Array::row(std::size_t i) const {
  if (type != Type::Float64) throw std::invalid_argument("Array::row: not a float64 array");
  if (i >= rows()) {
    throw std::out_of_range("Array::row: row " + std::to_string(i) + " of " + shape_string());
  }
  const size_t width = row_size();
  return std::vector<double>(f64.begin() + i * width, f64.begin() + (i + 1) * width);
}

std::string Array::shape_string() const { return shape_to_string(shape); }

// ---- DatasetWriter -------------------------------------------------------------------------

struct DatasetWriter::Impl {
  WriteOptions options;
  H5::H5File file;
  H5::Group data;
  H5::Group mask;
  bool has_mask = false;
};

DatasetWriter::DatasetWriter(const std::string& path, const std::string& env_args_json,
                             WriteOptions options)
    : impl_(new Impl), path_(path), partial_path_(path + ".partial") {
  if (options.image_gzip_level < 0 || options.image_gzip_level > 9) {
    throw std::invalid_argument("image_gzip_level must be 0..9");
  }
  impl_->options = options;
  impl_->file = create_partial_file(path_, partial_path_);
  try {
    impl_->data = impl_->file.createGroup("data");
    write_string_attr(impl_->data, "env_args", env_args_json);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot create dataset file '" + partial_path_ + "': " +
                             e.getDetailMsg());
  }
}

DatasetWriter::~DatasetWriter() {
  if (committed_) return;
  try {
    impl_->file.close();
  } catch (...) {
  }
  std::remove(partial_path_.c_str());
}

std::string DatasetWriter::write_demo(const Demo& demo) {
  if (committed_) throw std::logic_error("DatasetWriter: write_demo after commit");
  const std::string name = demo.name.empty() ? "demo_" + std::to_string(names_.size()) : demo.name;
  if (std::find(names_.begin(), names_.end(), name) != names_.end()) {
    throw std::invalid_argument("DatasetWriter: demo '" + name + "' was already written");
  }
  check_actions(name, demo.actions);
  const size_t n = demo.num_samples();
  check_rows(name, "states", demo.states, n);
  check_reward_done_sizes(name, demo.rewards, demo.dones, n);
  for (const auto* group : {&demo.obs, &demo.next_obs}) {
    for (const auto& [key, array] : *group) check_rows(name, "obs " + key, array, n);
  }
  try {
    H5::Group g = impl_->data.createGroup(name);
    write_int_attr(g, "num_samples", static_cast<int64_t>(n));
    if (!demo.model_file.empty()) write_string_attr(g, "model_file", demo.model_file);
    for (const auto& [key, value] : demo.int_attrs) write_int_attr(g, key, value);
    write_array(g, "states", demo.states, 0);
    write_array(g, "actions", demo.actions, 0);
    write_array(g, "rewards", Array::float64({n}, demo.rewards), 0);
    write_int_vector(g, "dones", demo.dones, H5::PredType::STD_I64LE);
    const int gzip = impl_->options.image_gzip_level;
    if (!demo.obs.empty()) {
      H5::Group obs = g.createGroup("obs");
      for (const auto& [key, array] : demo.obs) write_array(obs, key, array, gzip);
    }
    if (!demo.next_obs.empty()) {
      H5::Group next = g.createGroup("next_obs");
      for (const auto& [key, array] : demo.next_obs) write_array(next, key, array, gzip);
    }
  } catch (const H5::Exception& e) {
    throw std::runtime_error("writing " + name + " to '" + partial_path_ + "' failed: " +
                             e.getDetailMsg() + " (disk full?)");
  }
  names_.push_back(name);
  total_ += n;
  return name;
}

namespace {

// A filter key's demo names as Robomimic writes them: fixed-length, null-padded ASCII, what
// np.array(names, dtype='S') gives.
void write_names(H5::Group& mask, const std::string& key, const std::vector<std::string>& names) {
  size_t width = 1;
  for (const auto& name : names) width = std::max(width, name.size());
  H5::StrType type(H5::PredType::C_S1, width);
  type.setStrpad(H5T_STR_NULLPAD);
  type.setCset(H5T_CSET_ASCII);
  std::vector<char> buffer(names.size() * width, '\0');
  for (size_t i = 0; i < names.size(); ++i) std::copy(names[i].begin(), names[i].end(), buffer.begin() + i * width);
  const hsize_t dims[1] = {names.size()};
  H5::DataSet ds = mask.createDataSet(key, type, H5::DataSpace(1, dims));
  if (!buffer.empty()) ds.write(buffer.data(), type);
}

void check_filter_key_name(const std::string& key) {
  if (key.empty() || key.find('/') != std::string::npos)
    throw std::invalid_argument("filter key '" + key + "' must be a non-empty name without '/'");
}

}  // namespace

void DatasetWriter::write_filter_key(const std::string& key,
                                     const std::vector<std::string>& demo_names) {
  if (committed_) throw std::logic_error("DatasetWriter: write_filter_key after commit");
  check_filter_key_name(key);
  for (const auto& demo : demo_names) {
    if (std::find(names_.begin(), names_.end(), demo) == names_.end()) {
      throw std::invalid_argument("filter key '" + key + "' names demo '" + demo +
                                  "', which was not written");
    }
  }
  try {
    if (!impl_->has_mask) {
      impl_->mask = impl_->file.createGroup("mask");
      impl_->has_mask = true;
    }
    write_names(impl_->mask, key, demo_names);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("writing filter key '" + key + "' failed: " + e.getDetailMsg());
  }
}

void DatasetWriter::commit() {
  if (committed_) return;
  try {
    write_int_attr(impl_->data, "total", static_cast<int64_t>(total_));
    impl_->mask.close();
    impl_->data.close();
  } catch (const H5::Exception& e) {
    throw std::runtime_error("finishing '" + partial_path_ + "' failed: " + e.getDetailMsg());
  }
  close_and_rename(impl_->file, partial_path_, path_);
  committed_ = true;
}

// ---- DatasetReader -------------------------------------------------------------------------
//
// HDF5's C++ API throws H5::Exception, which is not a std::exception: every public function
// turns it into a std::runtime_error naming the file (the function-try-blocks below, or a try
// around its HDF5 calls).

namespace {

[[noreturn]] void corrupt(const std::string& what, const std::string& path, const H5::Exception& e) {
  throw std::runtime_error("cannot read " + what + " of '" + path + "' (corrupt?): " + e.getDetailMsg());
}

}  // namespace

struct DatasetReader::Impl {
  H5::H5File file;
  H5::Group data;
};

DatasetReader::DatasetReader(const std::string& path) : impl_(new Impl), path_(path) {
  impl_->file = open_dataset_file(path);
  try {
    impl_->data = impl_->file.openGroup("data");
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot open the data group of '" + path + "': " + e.getDetailMsg());
  }
  demo_names_ = list_demos(impl_->data, path);
  detail::check_demos_agree(impl_->data, demo_names_, path);
}

DatasetReader::~DatasetReader() = default;

void DatasetReader::require_demo(const std::string& name) const {
  detail::require_demo(demo_names_, name, path_);
}

std::size_t DatasetReader::total() const try {
  if (impl_->data.attrExists("total")) {
    return static_cast<size_t>(read_int_attr(impl_->data, "total"));
  }
  size_t total = 0;
  for (const auto& name : demo_names_) total += demo_info(name).num_samples;
  return total;
} catch (const H5::Exception& e) {
  corrupt("data.attrs['total']", path_, e);
}

std::string DatasetReader::env_args_json() const { return data_string_attr("env_args"); }

std::string DatasetReader::data_string_attr(const std::string& name) const {
  if (!has_data_attr(name)) return "";
  try {
    return read_string_attr(impl_->data, name);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error("'" + path_ + "': data " + e.what());
  } catch (const H5::Exception& e) {
    corrupt("data.attrs['" + name + "']", path_, e);
  }
}

bool DatasetReader::has_data_attr(const std::string& name) const try {
  return impl_->data.attrExists(name);
} catch (const H5::Exception& e) {
  corrupt("the attributes of data", path_, e);
}

std::vector<std::string> DatasetReader::filter_keys() const try {
  H5::Group root = impl_->file.openGroup("/");
  if (!link_exists(root, "mask")) return {};
  std::vector<std::string> keys = child_names(impl_->file.openGroup("mask"));
  std::sort(keys.begin(), keys.end());
  return keys;
} catch (const H5::Exception& e) {
  corrupt("the filter keys (mask)", path_, e);
}

std::vector<std::string> DatasetReader::filter(const std::string& key) const {
  const auto keys = filter_keys();
  if (std::find(keys.begin(), keys.end(), key) == keys.end()) {
    throw std::invalid_argument("no filter key '" + key + "' in '" + path_ +
                                "'; its filter keys are: " + join(keys));
  }
  try {
    return read_string_dataset(impl_->file.openDataSet("mask/" + key), "mask/" + key + " of '" + path_ + "'");
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read mask/" + key + " of '" + path_ + "': " + e.getDetailMsg());
  }
}

DemoInfo DatasetReader::demo_info(const std::string& name) const {
  require_demo(name);
  return read_demo_info(impl_->data, name, path_);
}

Array DatasetReader::read_array(const std::string& demo, const std::string& dataset) const {
  require_demo(demo);
  try {
    return read_dataset(open_demo_dataset(impl_->data.openGroup(demo), demo, dataset, path_),
                        demo + "/" + dataset + " of '" + path_ + "'");
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read " + demo + "/" + dataset + " of '" + path_ +
                             "' (corrupt?): " + e.getDetailMsg());
  }
}

Array DatasetReader::read_rows(const std::string& demo, const std::string& dataset,
                               std::size_t t0, std::size_t t1) const {
  require_demo(demo);
  try {
    return read_dataset_rows(open_demo_dataset(impl_->data.openGroup(demo), demo, dataset, path_),
                             t0, t1, demo + "/" + dataset + " of '" + path_ + "'");
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read " + demo + "/" + dataset + " of '" + path_ +
                             "' (corrupt?): " + e.getDetailMsg());
  }
}

Demo DatasetReader::read_demo(const std::string& name, const ReadOptions& options) const try {
  require_demo(name);
  Demo demo;
  demo.name = name;
  H5::Group g;
  try {
    g = impl_->data.openGroup(name);
    if (g.attrExists("model_file")) demo.model_file = read_string_attr(g, "model_file");
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read " + name + " of '" + path_ + "': " + e.getDetailMsg());
  }
  demo.actions = read_array(name, "actions");
  const size_t n = demo.actions.rows();
  if (link_exists(g, "states")) demo.states = read_array(name, "states");
  auto read_f64 = [&](const std::string& key) {
    try {
      return read_dataset_f64(g.openDataSet(key), name + "/" + key);
    } catch (const H5::Exception& e) {
      throw std::runtime_error("cannot read " + name + "/" + key + " of '" + path_ +
                               "' (corrupt?): " + e.getDetailMsg());
    }
  };
  // Through doubles: LIBERO's files store rewards and dones as uint8.
  if (link_exists(g, "rewards")) {
    demo.rewards = read_f64("rewards");
  } else {
    demo.rewards.assign(n, 0.0);  // Robomimic's raw demo.hdf5 files have no rewards
  }
  if (link_exists(g, "dones")) {
    for (double d : read_f64("dones")) {
      if (!(d >= -1e18 && d <= 1e18)) {  // NaN or beyond int64: a cast would be undefined
        std::ostringstream value;
        value << d;
        throw std::runtime_error(name + "/dones of '" + path_ + "' holds " + value.str() +
                                 ", not a done flag");
      }
      demo.dones.push_back(static_cast<int64_t>(d));
    }
  } else {
    demo.dones.assign(n, 0);
    if (n) demo.dones.back() = 1;
  }
  auto read_group = [&](const std::string& group, std::map<std::string, Array>& out) {
    if (!link_exists(g, group)) {
      if (!options.obs_keys.empty()) {
        throw std::invalid_argument(name + " of '" + path_ + "' has no '" + group +
                                    "' group; it has: " + join(child_names(g)));
      }
      return;
    }
    H5::Group obs = g.openGroup(group);
    const auto present = child_names(obs);
    if (options.obs_keys.empty()) {
      for (const auto& key : present) out[key] = read_array(name, group + "/" + key);
      return;
    }
    for (const auto& key : options.obs_keys) {
      if (std::find(present.begin(), present.end(), key) == present.end()) {
        throw std::invalid_argument("no observation key '" + key + "' in " + name + "/" + group +
                                    " of '" + path_ + "'; the keys are: " + join(present));
      }
      out[key] = read_array(name, group + "/" + key);
    }
  };
  if (options.obs) read_group("obs", demo.obs);
  if (options.next_obs) read_group("next_obs", demo.next_obs);
  try {
    demo.int_attrs = read_int_attrs(g);
    demo.int_attrs.erase("num_samples");
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read the attributes of " + name + ": " + e.getDetailMsg());
  }
  return demo;
} catch (const H5::Exception& e) {
  corrupt(name, path_, e);
}

// ---- filter keys ---------------------------------------------------------------------------

std::map<std::string, std::vector<std::string>> standard_filter_keys(
    const std::vector<std::string>& demo_names, double valid_fraction, uint64_t seed) {
  if (!(valid_fraction >= 0.0 && valid_fraction < 1.0)) {
    throw std::invalid_argument("valid_fraction must be in [0, 1)");
  }
  std::vector<std::string> shuffled = demo_names;
  std::mt19937_64 rng(seed);
  std::shuffle(shuffled.begin(), shuffled.end(), rng);
  const size_t n = shuffled.size();
  auto split = [&](const std::vector<std::string>& names, std::vector<std::string>& train,
                   std::vector<std::string>& valid) {
    size_t n_valid = static_cast<size_t>(std::llround(valid_fraction * names.size()));
    if (valid_fraction > 0 && names.size() >= 2) n_valid = std::max<size_t>(n_valid, 1);
    valid.assign(names.begin(), names.begin() + n_valid);
    train.assign(names.begin() + n_valid, names.end());
    auto by_index = [](std::vector<std::string>& v) { v = sorted_demo_names(v); };
    by_index(train);
    by_index(valid);
  };
  std::map<std::string, std::vector<std::string>> keys;
  split(shuffled, keys["train"], keys["valid"]);
  if (n > 0) {
    const size_t n20 = std::max<size_t>(1, static_cast<size_t>(std::llround(0.2 * n)));
    std::vector<std::string> subset(shuffled.end() - n20, shuffled.end());
    keys["20_percent"] = sorted_demo_names(subset);
    std::shuffle(subset.begin(), subset.end(), rng);
    split(subset, keys["20_percent_train"], keys["20_percent_valid"]);
  }
  return keys;
}

std::string demo_name_of(const std::string& name_or_index) {
  const bool index = !name_or_index.empty() && name_or_index.find_first_not_of("0123456789") == std::string::npos;
  return index ? "demo_" + name_or_index : name_or_index;
}

void add_filter_key(const std::string& path, const std::string& key, const std::vector<std::string>& demos, bool replace) {
  check_filter_key_name(key);
  {
    const DatasetReader reader(path);  // the file opens, and names the demos it has
    for (const auto& demo : demos)
      if (std::find(reader.demo_names().begin(), reader.demo_names().end(), demo) == reader.demo_names().end())
        throw std::invalid_argument("filter key '" + key + "' names demo '" + demo + "', which '" + path + "' does not have");
    const auto keys = reader.filter_keys();
    if (!replace && std::find(keys.begin(), keys.end(), key) != keys.end())
      throw std::invalid_argument("'" + path + "' already has filter key '" + key + "' (--replace to overwrite it)");
  }
  try {
    H5::H5File file(path, H5F_ACC_RDWR);
    H5::Group mask = link_exists(file, "mask") ? file.openGroup("mask") : file.createGroup("mask");
    if (link_exists(mask, key)) mask.unlink(key);
    write_names(mask, key, demos);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("writing filter key '" + key + "' into '" + path + "' failed: " + e.getDetailMsg());
  }
}

}  // namespace qwm::envs::dataset
