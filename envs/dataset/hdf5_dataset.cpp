#include "envs/dataset/hdf5_dataset.h"

#include <H5Cpp.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <numeric>
#include <random>
#include <set>
#include <stdexcept>

namespace qwm::envs::dataset {
namespace {

// The HDF5 library prints its error stack to stderr by default; our messages say it all.
void silence_hdf5() {
  static const bool silenced = [] {
    H5::Exception::dontPrint();
    return true;
  }();
  (void)silenced;
}

std::string join(const std::vector<std::string>& items) {
  if (items.empty()) return "(none)";
  std::string out;
  for (const auto& item : items) out += (out.empty() ? "" : ", ") + item;
  return out;
}

std::string shape_to_string(const std::vector<std::size_t>& shape) {
  std::string out = "[";
  for (size_t i = 0; i < shape.size(); ++i) out += (i ? ", " : "") + std::to_string(shape[i]);
  return out + "]";
}

bool link_exists(const H5::Group& group, const std::string& name) {
  return H5Lexists(group.getId(), name.c_str(), H5P_DEFAULT) > 0;
}

std::vector<std::string> child_names(const H5::Group& group) {
  std::vector<std::string> names;
  const hsize_t count = group.getNumObjs();
  for (hsize_t i = 0; i < count; ++i) names.push_back(group.getObjnameByIdx(i));
  return names;
}

bool is_group(const H5::Group& parent, const std::string& name) {
  return parent.childObjType(name) == H5O_TYPE_GROUP;
}

// demo_<integer> sorts by the integer; anything else after, by name.
std::vector<std::string> sorted_demo_names(std::vector<std::string> names) {
  auto index = [](const std::string& name) -> long long {
    if (name.rfind("demo_", 0) != 0 || name.size() == 5) return -1;
    for (size_t i = 5; i < name.size(); ++i) {
      if (name[i] < '0' || name[i] > '9') return -1;
    }
    return std::stoll(name.substr(5));
  };
  std::sort(names.begin(), names.end(), [&](const std::string& a, const std::string& b) {
    const long long ia = index(a), ib = index(b);
    if ((ia < 0) != (ib < 0)) return ia >= 0;
    if (ia >= 0 && ia != ib) return ia < ib;
    return a < b;
  });
  return names;
}

// ---- writing -------------------------------------------------------------------------------

void write_string_attr(H5::H5Object& object, const std::string& name, const std::string& value) {
  // Variable-length UTF-8, as h5py stores a Python str attribute.
  H5::StrType type(H5::PredType::C_S1, H5T_VARIABLE);
  type.setCset(H5T_CSET_UTF8);
  H5::Attribute attr = object.createAttribute(name, type, H5::DataSpace(H5S_SCALAR));
  attr.write(type, value);
}

void write_int_attr(H5::H5Object& object, const std::string& name, int64_t value) {
  H5::Attribute attr =
      object.createAttribute(name, H5::PredType::STD_I64LE, H5::DataSpace(H5S_SCALAR));
  attr.write(H5::PredType::NATIVE_INT64, &value);
}

std::vector<hsize_t> to_hsize(const std::vector<std::size_t>& shape) {
  return std::vector<hsize_t>(shape.begin(), shape.end());
}

void write_array(H5::Group& group, const std::string& name, const Array& array, int gzip_level) {
  const auto dims = to_hsize(array.shape);
  H5::DataSpace space(static_cast<int>(dims.size()), dims.data());
  if (array.type == Array::Type::UInt8) {
    H5::DSetCreatPropList props;
    if (gzip_level > 0 && array.rows() > 0) {
      auto chunk = dims;
      chunk[0] = 1;  // one frame per chunk: reading a frame decompresses only that frame
      props.setChunk(static_cast<int>(chunk.size()), chunk.data());
      props.setDeflate(static_cast<unsigned>(gzip_level));
    }
    H5::DataSet ds = group.createDataSet(name, H5::PredType::STD_U8LE, space, props);
    if (!array.u8.empty()) ds.write(array.u8.data(), H5::PredType::NATIVE_UINT8);
  } else {
    H5::DataSet ds = group.createDataSet(name, H5::PredType::IEEE_F64LE, space);
    if (!array.f64.empty()) ds.write(array.f64.data(), H5::PredType::NATIVE_DOUBLE);
  }
}

void check_rows(const std::string& demo, const std::string& what, const Array& array, size_t n) {
  if (array.shape.empty() || array.rows() != n) {
    throw std::invalid_argument("demo " + demo + ": " + what + " has shape " +
                                array.shape_string() + " but the demo has " + std::to_string(n) +
                                " samples (actions rows)");
  }
  const size_t stored = array.type == Array::Type::UInt8 ? array.u8.size() : array.f64.size();
  if (stored != array.element_count()) {
    throw std::invalid_argument("demo " + demo + ": " + what + " holds " + std::to_string(stored) +
                                " values, its shape " + array.shape_string() + " needs " +
                                std::to_string(array.element_count()));
  }
}

// ---- reading -------------------------------------------------------------------------------

std::string read_string_attr(const H5::H5Object& object, const std::string& name) {
  H5::Attribute attr = object.openAttribute(name);
  if (attr.getTypeClass() != H5T_STRING) {
    throw std::runtime_error("attribute '" + name + "' is not a string");
  }
  H5::StrType type = attr.getStrType();
  std::string value;
  attr.read(type, value);  // handles both variable- and fixed-length strings
  while (!value.empty() && value.back() == '\0') value.pop_back();
  return value;
}

int64_t read_int_attr(const H5::H5Object& object, const std::string& name) {
  H5::Attribute attr = object.openAttribute(name);
  const H5T_class_t cls = attr.getTypeClass();
  if (cls != H5T_INTEGER && cls != H5T_FLOAT) {
    throw std::runtime_error("attribute '" + name + "' is not a number");
  }
  if (attr.getSpace().getSimpleExtentNpoints() != 1) {
    throw std::runtime_error("attribute '" + name + "' is not a scalar");
  }
  int64_t value = 0;
  attr.read(H5::PredType::NATIVE_INT64, &value);
  return value;
}

std::vector<std::size_t> dataset_shape(const H5::DataSet& ds) {
  H5::DataSpace space = ds.getSpace();
  const int rank = space.getSimpleExtentNdims();
  std::vector<hsize_t> dims(static_cast<size_t>(rank));
  if (rank > 0) space.getSimpleExtentDims(dims.data());
  return std::vector<std::size_t>(dims.begin(), dims.end());
}

bool is_uint8(const H5::DataSet& ds) {
  if (ds.getTypeClass() != H5T_INTEGER) return false;
  H5::IntType type = ds.getIntType();
  return type.getSize() == 1 && type.getSign() == H5T_SGN_NONE;
}

std::string dtype_name(const H5::DataSet& ds) {
  const H5T_class_t cls = ds.getTypeClass();
  const size_t bytes = ds.getDataType().getSize();
  if (cls == H5T_FLOAT) return "float" + std::to_string(8 * bytes);
  if (cls == H5T_INTEGER) {
    const bool is_unsigned = ds.getIntType().getSign() == H5T_SGN_NONE;
    return (is_unsigned ? "uint" : "int") + std::to_string(8 * bytes);
  }
  if (cls == H5T_STRING) return "string";
  return "other";
}

Array read_dataset(const H5::DataSet& ds, const std::string& where) {
  const H5T_class_t cls = ds.getTypeClass();
  if (cls != H5T_INTEGER && cls != H5T_FLOAT) {
    throw std::runtime_error(where + " is not a numeric dataset (" + dtype_name(ds) + ")");
  }
  Array array;
  array.shape = dataset_shape(ds);
  const size_t count = array.element_count();
  if (is_uint8(ds)) {
    array.type = Array::Type::UInt8;
    array.u8.resize(count);
    if (count) ds.read(array.u8.data(), H5::PredType::NATIVE_UINT8);
  } else {
    // HDF5 converts float32 / integers to double on read.
    array.f64.resize(count);
    if (count) ds.read(array.f64.data(), H5::PredType::NATIVE_DOUBLE);
  }
  return array;
}

std::vector<std::string> read_string_dataset(const H5::DataSet& ds, const std::string& where) {
  if (ds.getTypeClass() != H5T_STRING) {
    throw std::runtime_error(where + " is not a list of strings (" + dtype_name(ds) + ")");
  }
  H5::DataSpace space = ds.getSpace();
  const size_t count = static_cast<size_t>(space.getSimpleExtentNpoints());
  std::vector<std::string> out;
  if (count == 0) return out;
  H5::StrType stored = ds.getStrType();
  if (stored.isVariableStr()) {
    H5::StrType memory(H5::PredType::C_S1, H5T_VARIABLE);
    memory.setCset(stored.getCset());  // h5py writes UTF-8; HDF5 won't convert between charsets
    std::vector<char*> buffer(count, nullptr);
    ds.read(buffer.data(), memory, space, space);
    for (char* s : buffer) out.emplace_back(s ? s : "");
    H5Dvlen_reclaim(memory.getId(), space.getId(), H5P_DEFAULT, buffer.data());
  } else {
    // Fixed length (numpy dtype 'S'): null-padded, not null-terminated when full.
    const size_t width = stored.getSize();
    H5::StrType memory(H5::PredType::C_S1, width);
    memory.setStrpad(H5T_STR_NULLPAD);
    memory.setCset(stored.getCset());
    std::vector<char> buffer(count * width, '\0');
    ds.read(buffer.data(), memory, space, space);
    for (size_t i = 0; i < count; ++i) {
      std::string s(buffer.data() + i * width, width);
      s.erase(std::find(s.begin(), s.end(), '\0'), s.end());
      while (!s.empty() && s.back() == ' ') s.pop_back();  // space-padded variants
      out.push_back(s);
    }
  }
  return out;
}

// Every dataset under `group`, keyed by its path relative to `group`.
void visit_datasets(const H5::Group& group, const std::string& prefix,
                    const std::function<void(const std::string&, const H5::DataSet&)>& visit) {
  for (const auto& name : child_names(group)) {
    const H5O_type_t type = group.childObjType(name);
    if (type == H5O_TYPE_GROUP) {
      visit_datasets(group.openGroup(name), prefix + name + "/", visit);
    } else if (type == H5O_TYPE_DATASET) {
      visit(prefix + name, group.openDataSet(name));
    }
  }
}

}  // namespace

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
  silence_hdf5();
  if (options.image_gzip_level < 0 || options.image_gzip_level > 9) {
    throw std::invalid_argument("image_gzip_level must be 0..9");
  }
  impl_->options = options;
  const auto folder = std::filesystem::path(path).parent_path();
  if (!folder.empty() && !std::filesystem::is_directory(folder)) {
    throw std::runtime_error("cannot write dataset '" + path + "': folder '" + folder.string() +
                             "' does not exist");
  }
  try {
    impl_->file = H5::H5File(partial_path_, H5F_ACC_TRUNC);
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
  const size_t n = demo.num_samples();
  if (n == 0) throw std::invalid_argument("demo " + name + " has no samples (empty actions)");
  if (demo.actions.type != Array::Type::Float64 || demo.actions.shape.size() != 2) {
    throw std::invalid_argument("demo " + name + ": actions must be float64 [N, A], got " +
                                demo.actions.shape_string());
  }
  check_rows(name, "actions", demo.actions, n);
  for (double a : demo.actions.f64) {
    if (!std::isfinite(a) || a < -1.0 || a > 1.0) {
      throw std::invalid_argument("demo " + name + ": actions must be finite and in [-1, 1], found " +
                                  std::to_string(a));
    }
  }
  check_rows(name, "states", demo.states, n);
  if (demo.rewards.size() != n || demo.dones.size() != n) {
    throw std::invalid_argument("demo " + name + ": rewards/dones have " +
                                std::to_string(demo.rewards.size()) + "/" +
                                std::to_string(demo.dones.size()) + " entries, expected " +
                                std::to_string(n));
  }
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
    {
      const hsize_t dims[1] = {n};
      H5::DataSet ds = g.createDataSet("dones", H5::PredType::STD_I64LE, H5::DataSpace(1, dims));
      ds.write(demo.dones.data(), H5::PredType::NATIVE_INT64);
    }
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

void DatasetWriter::write_filter_key(const std::string& key,
                                     const std::vector<std::string>& demo_names) {
  if (committed_) throw std::logic_error("DatasetWriter: write_filter_key after commit");
  if (key.empty() || key.find('/') != std::string::npos) {
    throw std::invalid_argument("filter key '" + key + "' must be a non-empty name without '/'");
  }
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
    // Fixed-length, null-padded ASCII: what np.array(names, dtype='S') gives in Robomimic.
    size_t width = 1;
    for (const auto& demo : demo_names) width = std::max(width, demo.size());
    H5::StrType type(H5::PredType::C_S1, width);
    type.setStrpad(H5T_STR_NULLPAD);
    type.setCset(H5T_CSET_ASCII);
    std::vector<char> buffer(demo_names.size() * width, '\0');
    for (size_t i = 0; i < demo_names.size(); ++i) {
      std::copy(demo_names[i].begin(), demo_names[i].end(), buffer.begin() + i * width);
    }
    const hsize_t dims[1] = {demo_names.size()};
    H5::DataSet ds = impl_->mask.createDataSet(key, type, H5::DataSpace(1, dims));
    if (!buffer.empty()) ds.write(buffer.data(), type);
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
    impl_->file.close();
  } catch (const H5::Exception& e) {
    throw std::runtime_error("finishing '" + partial_path_ + "' failed: " + e.getDetailMsg());
  }
  std::error_code error;
  std::filesystem::rename(partial_path_, path_, error);
  if (error) {
    throw std::runtime_error("cannot rename '" + partial_path_ + "' to '" + path_ +
                             "': " + error.message());
  }
  committed_ = true;
}

// ---- DatasetReader -------------------------------------------------------------------------

struct DatasetReader::Impl {
  H5::H5File file;
  H5::Group data;
};

DatasetReader::DatasetReader(const std::string& path) : impl_(new Impl), path_(path) {
  silence_hdf5();
  if (!std::filesystem::exists(path)) {
    throw std::runtime_error("dataset file '" + path + "' does not exist");
  }
  bool hdf5 = false;
  try {
    hdf5 = H5::H5File::isHdf5(path);
  } catch (const H5::Exception&) {
    hdf5 = false;
  }
  if (!hdf5) {
    throw std::runtime_error("'" + path + "' is not an HDF5 file (corrupt or another format)");
  }
  try {
    impl_->file = H5::H5File(path, H5F_ACC_RDONLY);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot open HDF5 file '" + path + "' (corrupt or truncated?): " +
                             e.getDetailMsg());
  }
  if (!link_exists(impl_->file.openGroup("/"), "data") || !is_group(impl_->file.openGroup("/"), "data")) {
    throw std::runtime_error("'" + path + "' has no 'data' group: not a Robomimic-layout dataset "
                             "(top-level entries: " + join(child_names(impl_->file.openGroup("/"))) + ")");
  }
  try {
    impl_->data = impl_->file.openGroup("data");
    std::vector<std::string> names;
    for (const auto& name : child_names(impl_->data)) {
      if (is_group(impl_->data, name)) names.push_back(name);
    }
    demo_names_ = sorted_demo_names(std::move(names));
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot list the demos of '" + path + "' (corrupt?): " +
                             e.getDetailMsg());
  }
}

DatasetReader::~DatasetReader() = default;

void DatasetReader::require_demo(const std::string& name) const {
  if (std::find(demo_names_.begin(), demo_names_.end(), name) == demo_names_.end()) {
    std::vector<std::string> shown(demo_names_.begin(),
                                   demo_names_.begin() + std::min<size_t>(demo_names_.size(), 10));
    throw std::invalid_argument("no demo '" + name + "' in '" + path_ + "'; it has " +
                                std::to_string(demo_names_.size()) + " demos: " + join(shown) +
                                (demo_names_.size() > 10 ? ", ..." : ""));
  }
}

std::size_t DatasetReader::total() const {
  if (impl_->data.attrExists("total")) {
    return static_cast<size_t>(read_int_attr(impl_->data, "total"));
  }
  size_t total = 0;
  for (const auto& name : demo_names_) total += demo_info(name).num_samples;
  return total;
}

std::string DatasetReader::env_args_json() const {
  if (!impl_->data.attrExists("env_args")) return "";
  return read_string_attr(impl_->data, "env_args");
}

std::vector<std::string> DatasetReader::filter_keys() const {
  H5::Group root = impl_->file.openGroup("/");
  if (!link_exists(root, "mask")) return {};
  std::vector<std::string> keys = child_names(impl_->file.openGroup("mask"));
  std::sort(keys.begin(), keys.end());
  return keys;
}

std::vector<std::string> DatasetReader::filter(const std::string& key) const {
  const auto keys = filter_keys();
  if (std::find(keys.begin(), keys.end(), key) == keys.end()) {
    throw std::invalid_argument("no filter key '" + key + "' in '" + path_ +
                                "'; its filter keys are: " + join(keys));
  }
  try {
    return read_string_dataset(impl_->file.openDataSet("mask/" + key), "mask/" + key);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read mask/" + key + " of '" + path_ + "': " + e.getDetailMsg());
  }
}

DemoInfo DatasetReader::demo_info(const std::string& name) const {
  require_demo(name);
  DemoInfo info;
  info.name = name;
  try {
    H5::Group g = impl_->data.openGroup(name);
    info.has_model_file = g.attrExists("model_file");
    for (int i = 0; i < g.getNumAttrs(); ++i) {
      H5::Attribute attr = g.openAttribute(static_cast<unsigned>(i));
      if (attr.getTypeClass() == H5T_INTEGER && attr.getSpace().getSimpleExtentNpoints() == 1) {
        int64_t value = 0;
        attr.read(H5::PredType::NATIVE_INT64, &value);
        info.int_attrs[attr.getName()] = value;
      }
    }
    visit_datasets(g, "", [&](const std::string& key, const H5::DataSet& ds) {
      info.datasets[key] = dataset_shape(ds);
      info.dtypes[key] = dtype_name(ds);
    });
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read " + name + " of '" + path_ + "': " + e.getDetailMsg());
  }
  if (info.int_attrs.count("num_samples")) {
    info.num_samples = static_cast<size_t>(info.int_attrs["num_samples"]);
  } else if (info.datasets.count("actions") && !info.datasets["actions"].empty()) {
    info.num_samples = info.datasets["actions"][0];
  }
  return info;
}

Array DatasetReader::read_array(const std::string& demo, const std::string& dataset) const {
  require_demo(demo);
  try {
    H5::Group g = impl_->data.openGroup(demo);
    // Walk the path so that a missing piece is reported with what exists beside it.
    H5::Group parent = g;
    std::string rest = dataset, walked;
    for (size_t slash; (slash = rest.find('/')) != std::string::npos;) {
      const std::string part = rest.substr(0, slash);
      if (!link_exists(parent, part) || !is_group(parent, part)) {
        throw std::invalid_argument("no group '" + walked + part + "' in " + demo + " of '" +
                                    path_ + "'; it has: " + join(child_names(parent)));
      }
      parent = parent.openGroup(part);
      walked += part + "/";
      rest = rest.substr(slash + 1);
    }
    if (!link_exists(parent, rest)) {
      throw std::invalid_argument("no key '" + dataset + "' in " + demo + " of '" + path_ +
                                  "'; " + (walked.empty() ? "it" : walked) + " has: " +
                                  join(child_names(parent)));
    }
    return read_dataset(parent.openDataSet(rest), demo + "/" + dataset);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read " + demo + "/" + dataset + " of '" + path_ +
                             "' (corrupt?): " + e.getDetailMsg());
  }
}

Demo DatasetReader::read_demo(const std::string& name, const ReadOptions& options) const {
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
  if (link_exists(g, "rewards")) {
    demo.rewards = read_array(name, "rewards").f64;
  } else {
    demo.rewards.assign(n, 0.0);  // Robomimic's raw demo.hdf5 files have no rewards
  }
  if (link_exists(g, "dones")) {
    for (double d : read_array(name, "dones").f64) demo.dones.push_back(static_cast<int64_t>(d));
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
    for (int i = 0; i < g.getNumAttrs(); ++i) {
      H5::Attribute attr = g.openAttribute(static_cast<unsigned>(i));
      const std::string attr_name = attr.getName();
      if (attr_name != "num_samples" && attr.getTypeClass() == H5T_INTEGER &&
          attr.getSpace().getSimpleExtentNpoints() == 1) {
        int64_t value = 0;
        attr.read(H5::PredType::NATIVE_INT64, &value);
        demo.int_attrs[attr_name] = value;
      }
    }
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read the attributes of " + name + ": " + e.getDetailMsg());
  }
  return demo;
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

}  // namespace qwm::envs::dataset
