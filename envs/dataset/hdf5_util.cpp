#include "envs/dataset/hdf5_util.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

#include "envs/dataset/child_read.h"

namespace qwm::envs::dataset::detail {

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

std::vector<hsize_t> to_hsize(const std::vector<std::size_t>& shape) {
  return std::vector<hsize_t>(shape.begin(), shape.end());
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

std::vector<std::string> sorted_demo_names(std::vector<std::string> names) {
  auto index = [](const std::string& name) -> long long {
    // More than 18 digits would overflow stoll: such a name sorts by name, after the others.
    if (name.rfind("demo_", 0) != 0 || name.size() == 5 || name.size() > 5 + 18) return -1;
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

// ---- files -----------------------------------------------------------------------------------

H5::H5File create_partial_file(const std::string& final_path, const std::string& partial_path) {
  silence_hdf5();
  const auto folder = std::filesystem::path(final_path).parent_path();
  if (!folder.empty() && !std::filesystem::is_directory(folder)) {
    throw std::runtime_error("cannot write dataset '" + final_path + "': folder '" +
                             folder.string() + "' does not exist");
  }
  try {
    return H5::H5File(partial_path, H5F_ACC_TRUNC);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot create dataset file '" + partial_path + "': " +
                             e.getDetailMsg());
  }
}

void close_and_rename(H5::H5File& file, const std::string& partial_path,
                      const std::string& final_path) {
  try {
    file.close();
  } catch (const H5::Exception& e) {
    throw std::runtime_error("finishing '" + partial_path + "' failed: " + e.getDetailMsg());
  }
  std::error_code error;
  std::filesystem::rename(partial_path, final_path, error);
  if (error) {
    throw std::runtime_error("cannot rename '" + partial_path + "' to '" + final_path +
                             "': " + error.message());
  }
}

H5::H5File open_dataset_file(const std::string& path) {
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
  walk_metadata_in_child(path);
  H5::H5File file;
  try {
    file = H5::H5File(path, H5F_ACC_RDONLY);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot open HDF5 file '" + path + "' (corrupt or truncated?): " +
                             e.getDetailMsg());
  }
  bool has_data = false;
  std::string entries;
  try {
    const H5::Group root = file.openGroup("/");
    has_data = link_exists(root, "data") && is_group(root, "data");
    if (!has_data) entries = join(child_names(root));
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read the top-level group of '" + path + "' (corrupt?): " +
                             e.getDetailMsg());
  }
  if (!has_data) {
    throw std::runtime_error("'" + path + "' has no 'data' group: not a Robomimic- or "
                             "LIBERO-layout dataset (top-level entries: " + entries + ")");
  }
  return file;
}

std::vector<std::string> list_demos(const H5::Group& data, const std::string& path) {
  try {
    std::vector<std::string> names;
    for (const auto& name : child_names(data)) {
      if (is_group(data, name)) names.push_back(name);
    }
    return sorted_demo_names(std::move(names));
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot list the demos of '" + path + "' (corrupt?): " +
                             e.getDetailMsg());
  }
}

void require_demo(const std::vector<std::string>& names, const std::string& name,
                  const std::string& path) {
  if (std::find(names.begin(), names.end(), name) != names.end()) return;
  std::vector<std::string> shown(names.begin(), names.begin() + std::min<size_t>(names.size(), 10));
  throw std::invalid_argument("no demo '" + name + "' in '" + path + "'; it has " +
                              std::to_string(names.size()) + " demos: " + join(shown) +
                              (names.size() > 10 ? ", ..." : ""));
}

// ---- attributes ------------------------------------------------------------------------------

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

void write_f64_array_attr(H5::H5Object& object, const std::string& name,
                          const std::vector<double>& values) {
  const hsize_t dims[1] = {values.size()};
  H5::Attribute attr =
      object.createAttribute(name, H5::PredType::IEEE_F64LE, H5::DataSpace(1, dims));
  if (!values.empty()) attr.write(H5::PredType::NATIVE_DOUBLE, values.data());
}

std::string read_string_attr(const H5::H5Object& object, const std::string& name) {
  H5::Attribute attr = object.openAttribute(name);
  if (attr.getTypeClass() != H5T_STRING) {
    throw std::runtime_error("attribute '" + name + "' is not a string");
  }
  H5::StrType type = attr.getStrType();
  auto read = [&] {
    std::string value;
    try {
      attr.read(type, value);  // handles both variable- and fixed-length strings
    } catch (const H5::Exception& e) {
      throw std::runtime_error("attribute '" + name + "' cannot be read: " + e.getDetailMsg());
    }
    return std::vector<std::string>{value};
  };
  std::string value = (type.isVariableStr() ? read_strings_in_child(read, "attribute '" + name + "'") : read()).at(0);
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

std::vector<double> read_f64_array_attr(const H5::H5Object& object, const std::string& name) {
  H5::Attribute attr = object.openAttribute(name);
  const H5T_class_t cls = attr.getTypeClass();
  if (cls != H5T_INTEGER && cls != H5T_FLOAT) {
    throw std::runtime_error("attribute '" + name + "' is not numeric");
  }
  std::vector<double> values(static_cast<size_t>(attr.getSpace().getSimpleExtentNpoints()));
  if (!values.empty()) attr.read(H5::PredType::NATIVE_DOUBLE, values.data());
  return values;
}

std::map<std::string, int64_t> read_int_attrs(const H5::H5Object& object) {
  std::map<std::string, int64_t> out;
  for (int i = 0; i < object.getNumAttrs(); ++i) {
    H5::Attribute attr = object.openAttribute(static_cast<unsigned>(i));
    if (attr.getTypeClass() == H5T_INTEGER && attr.getSpace().getSimpleExtentNpoints() == 1) {
      int64_t value = 0;
      attr.read(H5::PredType::NATIVE_INT64, &value);
      out[attr.getName()] = value;
    }
  }
  return out;
}

// ---- datasets --------------------------------------------------------------------------------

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

void write_int_vector(H5::Group& group, const std::string& name,
                      const std::vector<int64_t>& values, const H5::PredType& file_type) {
  const hsize_t dims[1] = {values.size()};
  H5::DataSet ds = group.createDataSet(name, file_type, H5::DataSpace(1, dims));
  if (!values.empty()) ds.write(values.data(), H5::PredType::NATIVE_INT64);
}

std::vector<std::size_t> dataset_shape(const H5::DataSet& ds) {
  H5::DataSpace space = ds.getSpace();
  const int rank = space.getSimpleExtentNdims();
  std::vector<hsize_t> dims(static_cast<size_t>(rank));
  if (rank > 0) space.getSimpleExtentDims(dims.data());
  return std::vector<std::size_t>(dims.begin(), dims.end());
}

namespace {

bool is_uint8(const H5::DataSet& ds) {
  if (ds.getTypeClass() != H5T_INTEGER) return false;
  H5::IntType type = ds.getIntType();
  return type.getSize() == 1 && type.getSign() == H5T_SGN_NONE;
}

void require_numeric(const H5::DataSet& ds, const std::string& where) {
  const H5T_class_t cls = ds.getTypeClass();
  if (cls != H5T_INTEGER && cls != H5T_FLOAT) {
    throw std::runtime_error(where + " is not a numeric dataset (" + dtype_name(ds) + ")");
  }
}

// Reads `array.shape` values from `file_space` (the whole dataset or a hyperslab of it).
void read_into(const H5::DataSet& ds, Array& array, const H5::DataSpace& file_space) {
  const size_t count = array.element_count();
  if (count == 0) return;
  const auto dims = to_hsize(array.shape);
  const H5::DataSpace memory(static_cast<int>(dims.size()), dims.data());
  if (is_uint8(ds)) {
    array.type = Array::Type::UInt8;
    array.u8.resize(count);
    ds.read(array.u8.data(), H5::PredType::NATIVE_UINT8, memory, file_space);
  } else {
    // HDF5 converts float32 / integers to double on read.
    array.f64.resize(count);
    ds.read(array.f64.data(), H5::PredType::NATIVE_DOUBLE, memory, file_space);
  }
}

}  // namespace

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
  require_numeric(ds, where);
  Array array;
  array.type = is_uint8(ds) ? Array::Type::UInt8 : Array::Type::Float64;
  array.shape = dataset_shape(ds);
  read_into(ds, array, ds.getSpace());
  return array;
}

Array read_dataset_rows(const H5::DataSet& ds, std::size_t t0, std::size_t t1,
                        const std::string& where) {
  require_numeric(ds, where);
  Array array;
  array.type = is_uint8(ds) ? Array::Type::UInt8 : Array::Type::Float64;
  array.shape = dataset_shape(ds);
  if (array.shape.empty()) throw std::runtime_error(where + " is a scalar, it has no rows");
  const size_t rows = array.shape[0];
  if (t0 > t1 || t1 > rows) {
    throw std::out_of_range(where + ": rows [" + std::to_string(t0) + ", " + std::to_string(t1) +
                            ") are outside its " + std::to_string(rows) + " rows");
  }
  array.shape[0] = t1 - t0;
  if (t0 == t1) return array;
  H5::DataSpace file_space = ds.getSpace();
  std::vector<hsize_t> start(array.shape.size(), 0), count = to_hsize(array.shape);
  start[0] = t0;
  file_space.selectHyperslab(H5S_SELECT_SET, count.data(), start.data());
  read_into(ds, array, file_space);
  return array;
}

std::vector<double> read_dataset_f64(const H5::DataSet& ds, const std::string& where) {
  require_numeric(ds, where);
  std::vector<double> values(static_cast<size_t>(ds.getSpace().getSimpleExtentNpoints()));
  if (!values.empty()) ds.read(values.data(), H5::PredType::NATIVE_DOUBLE);
  return values;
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
    out = read_strings_in_child(
        [&] {
          std::vector<std::string> strings;
          std::vector<char*> buffer(count, nullptr);
          try {
            ds.read(buffer.data(), memory, space, space);
          } catch (const H5::Exception& e) {
            throw std::runtime_error(where + " cannot be read: " + e.getDetailMsg());
          }
          for (char* s : buffer) strings.emplace_back(s ? s : "");
          H5Dvlen_reclaim(memory.getId(), space.getId(), H5P_DEFAULT, buffer.data());
          return strings;
        },
        where);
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

H5::DataSet open_demo_dataset(const H5::Group& demo_group, const std::string& demo,
                              const std::string& dataset, const std::string& path) {
  // Walk the path so that a missing piece is reported with what exists beside it.
  H5::Group parent = demo_group;
  std::string rest = dataset, walked;
  for (size_t slash; (slash = rest.find('/')) != std::string::npos;) {
    const std::string part = rest.substr(0, slash);
    if (!link_exists(parent, part) || !is_group(parent, part)) {
      throw std::invalid_argument("no group '" + walked + part + "' in " + demo + " of '" + path +
                                  "'; it has: " + join(child_names(parent)));
    }
    parent = parent.openGroup(part);
    walked += part + "/";
    rest = rest.substr(slash + 1);
  }
  if (!link_exists(parent, rest)) {
    throw std::invalid_argument("no key '" + dataset + "' in " + demo + " of '" + path + "'; " +
                                (walked.empty() ? "it" : walked) + " has: " +
                                join(child_names(parent)));
  }
  return parent.openDataSet(rest);
}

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

DemoInfo read_demo_info(const H5::Group& data, const std::string& name, const std::string& path) {
  DemoInfo info;
  info.name = name;
  try {
    H5::Group g = data.openGroup(name);
    info.has_model_file = g.attrExists("model_file");
    info.int_attrs = read_int_attrs(g);
    visit_datasets(g, "", [&](const std::string& key, const H5::DataSet& ds) {
      info.datasets[key] = dataset_shape(ds);
      info.dtypes[key] = dtype_name(ds);
    });
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read " + name + " of '" + path + "': " + e.getDetailMsg());
  }
  if (info.int_attrs.count("num_samples")) {
    info.num_samples = static_cast<size_t>(info.int_attrs["num_samples"]);
  } else if (info.datasets.count("actions") && !info.datasets["actions"].empty()) {
    info.num_samples = info.datasets["actions"][0];
  }
  return info;
}

void check_demos_agree(const H5::Group& data, const std::vector<std::string>& names, const std::string& path) {
  if (names.size() < 2) return;
  const DemoInfo first = read_demo_info(data, names.front(), path);
  auto per_step = [](std::vector<std::size_t> shape) {
    if (!shape.empty()) shape.erase(shape.begin());
    return shape;
  };
  auto described = [&](const std::string& dtype, const std::vector<std::size_t>& shape) {
    std::string text = dtype + " [T";
    for (auto d : per_step(shape)) text += ", " + std::to_string(d);
    return text + "]";
  };
  for (size_t k = 1; k < names.size(); ++k) {
    const DemoInfo demo = read_demo_info(data, names[k], path);
    for (const auto& [key, shape] : demo.datasets) {
      const auto expected = first.datasets.find(key);
      if (expected == first.datasets.end()) continue;
      const std::string& dtype = demo.dtypes.at(key);
      const std::string& expected_dtype = first.dtypes.at(key);
      if (dtype != expected_dtype || per_step(shape) != per_step(expected->second))
        throw std::invalid_argument("'" + path + "': data/" + names[k] + "/" + key + " is " + described(dtype, shape) +
                                    " but data/" + names.front() + "/" + key + " is " +
                                    described(expected_dtype, expected->second) +
                                    ": the file's demos disagree (a damaged or merged file?)");
    }
  }
}

// ---- validation ------------------------------------------------------------------------------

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

void check_actions(const std::string& demo, const Array& actions, size_t action_dim) {
  const size_t n = actions.rows();
  if (n == 0) throw std::invalid_argument("demo " + demo + " has no samples (empty actions)");
  if (actions.type != Array::Type::Float64 || actions.shape.size() != 2 ||
      (action_dim > 0 && actions.shape[1] != action_dim)) {
    throw std::invalid_argument(
        "demo " + demo + ": actions must be float64 [N, " +
        (action_dim > 0 ? std::to_string(action_dim) : std::string("A")) + "], got " +
        actions.shape_string() + (actions.type == Array::Type::UInt8 ? " uint8" : ""));
  }
  check_rows(demo, "actions", actions, n);
  for (double a : actions.f64) {
    if (!std::isfinite(a) || a < -1.0 || a > 1.0) {
      throw std::invalid_argument("demo " + demo +
                                  ": actions must be finite and in [-1, 1], found " +
                                  std::to_string(a));
    }
  }
}

void check_reward_done_sizes(const std::string& demo, const std::vector<double>& rewards,
                             const std::vector<int64_t>& dones, size_t n) {
  if (rewards.size() != n || dones.size() != n) {
    throw std::invalid_argument("demo " + demo + ": rewards/dones have " +
                                std::to_string(rewards.size()) + "/" +
                                std::to_string(dones.size()) + " entries, expected " +
                                std::to_string(n));
  }
}

}  // namespace qwm::envs::dataset::detail
