#include "envs/dataset/libero_dataset.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "envs/dataset/hdf5_util.h"

namespace qwm::envs::dataset {

using namespace detail;

namespace {

constexpr const char* kAgentview = "obs/agentview_rgb";
constexpr const char* kLiberoNeeds = "obs/agentview_rgb, obs/eye_in_hand_rgb, data attr problem_info";
constexpr const char* kRobomimicNeeds = "obs/object, obs/robot0_eef_pos, ... and no obs/agentview_rgb";

Layout layout_from(bool has_problem_info, const std::string& tag, bool has_agentview) {
  return has_problem_info || tag == kLiberoTag || has_agentview ? Layout::Libero
                                                                : Layout::Robomimic;
}

// "low-dim" or "image" for a Robomimic file, by its first demo's obs.
std::string robomimic_kind(const DemoInfo* first) {
  if (first) {
    for (const auto& [key, dtype] : first->dtypes) {
      if (key.rfind("obs/", 0) == 0 && dtype == "uint8") return "image";
    }
  }
  return "low-dim";
}

// `found_detail`: "low-dim" / "image" for a Robomimic file, the instruction for a LIBERO one.
std::string mismatch_message(const std::string& path, const std::string& found_detail,
                             Layout expected, const std::string& task) {
  const std::string found =
      expected == Layout::Libero
          ? "a robomimic " + found_detail + " file"
          : "a LIBERO pixel file" + (found_detail.empty() ? "" : " (\"" + found_detail + "\")");
  const std::string wanted = expected == Layout::Libero
                                 ? fmt::format("a LIBERO pixel file ({})", kLiberoNeeds)
                                 : fmt::format("a robomimic low-dim file ({})", kRobomimicNeeds);
  if (task.empty()) return fmt::format("'{}' is {}, not {}", path, found, wanted);
  return fmt::format("'{}' is {}, but task {} needs {}", path, found, task, wanted);
}

LiberoProblemInfo parse_problem_info(const std::string& text, const std::string& path) {
  LiberoProblemInfo info;
  if (text.empty()) return info;
  const auto json = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (!json.is_object()) {
    throw std::runtime_error("'" + path + "': data attr problem_info is not a JSON object: " +
                             text.substr(0, 80));
  }
  auto get = [&](const char* key) {
    return json.contains(key) && json[key].is_string() ? json[key].get<std::string>() : "";
  };
  info.problem_name = get("problem_name");
  info.domain_name = get("domain_name");
  info.language_instruction = get("language_instruction");
  return info;
}

bool is_image_shape(const Array& array) {
  return array.shape.size() == 4 && array.shape[3] == 3;
}

// Images of LIBERO's obs: rgb frames, and depth maps (LIBERO's --use-depth) which share the
// upside-down convention.
bool is_image_obs(const std::string& key, const Array& array) {
  if (array.shape.size() != 4) return false;
  const bool depth = key.size() >= 6 && key.compare(key.size() - 6, 6, "_depth") == 0;
  return array.is_image() || depth;
}

std::string sizes_string(const Array& image) {
  return fmt::format("{} x {}", image.shape[1], image.shape[2]);
}

}  // namespace

// ---- layouts ---------------------------------------------------------------------------------

const char* layout_name(Layout layout) {
  return layout == Layout::Libero ? "libero" : "robomimic";
}

Layout detect_layout(const DatasetReader& reader) {
  bool has_agentview = false;
  if (!reader.demo_names().empty()) {
    has_agentview = reader.demo_info(reader.demo_names().front()).datasets.count(kAgentview) > 0;
  }
  return layout_from(reader.has_data_attr("problem_info"), reader.data_string_attr("tag"),
                     has_agentview);
}

Layout detect_layout(const std::string& path) { return detect_layout(DatasetReader(path)); }

void require_layout(const DatasetReader& reader, Layout expected, const std::string& task) {
  const Layout found = detect_layout(reader);
  if (found == expected) return;
  std::string detail;
  if (found == Layout::Robomimic) {
    const auto& names = reader.demo_names();
    const DemoInfo first = names.empty() ? DemoInfo{} : reader.demo_info(names.front());
    detail = robomimic_kind(names.empty() ? nullptr : &first);
  } else {
    detail = libero_instruction(reader);
  }
  throw std::invalid_argument(mismatch_message(reader.path(), detail, expected, task));
}

void require_layout(const std::string& path, Layout expected, const std::string& task) {
  require_layout(DatasetReader(path), expected, task);
}

std::string libero_instruction(const DatasetReader& reader) {
  return parse_problem_info(reader.data_string_attr("problem_info"), reader.path())
      .language_instruction;
}

// ---- keys ------------------------------------------------------------------------------------

const std::vector<std::string>& libero_image_keys() {
  static const std::vector<std::string> keys = {"agentview_rgb", "eye_in_hand_rgb"};
  return keys;
}

const std::vector<std::pair<std::string, std::size_t>>& libero_low_dim_keys() {
  static const std::vector<std::pair<std::string, std::size_t>> keys = {
      {"gripper_states", 2}, {"joint_states", 7}, {"ee_states", 6}, {"ee_pos", 3}, {"ee_ori", 3}};
  return keys;
}

std::string default_libero_env_args(const LiberoMeta& meta) {
  const nlohmann::json env_args = {{"type", 1},
                                   {"env_name", meta.env_name},
                                   {"problem_name", meta.problem_info.problem_name},
                                   {"bddl_file", meta.bddl_file_name},
                                   {"env_kwargs", nlohmann::json::object()}};
  return env_args.dump();
}

Array libero_robot_states(const std::map<std::string, Array>& obs) {
  for (const char* key : {"gripper_states", "ee_pos", "ee_ori"}) {
    if (!obs.count(key) || obs.at(key).is_image() || obs.at(key).shape.size() != 2) {
      throw std::invalid_argument(std::string("robot_states needs float64 obs ") + key +
                                  " [T, d]");
    }
  }
  const Array &gripper = obs.at("gripper_states"), &pos = obs.at("ee_pos"), &ori = obs.at("ee_ori");
  const size_t n = gripper.rows();
  if (pos.rows() != n || ori.rows() != n || gripper.shape[1] != 2 || pos.shape[1] != 3 ||
      ori.shape[1] != 3) {
    throw std::invalid_argument("robot_states needs gripper_states [T, 2], ee_pos [T, 3], ee_ori "
                                "[T, 3]; got " + gripper.shape_string() + ", " +
                                pos.shape_string() + ", " + ori.shape_string());
  }
  std::vector<double> values;
  values.reserve(n * kLiberoRobotStateDim);
  for (size_t t = 0; t < n; ++t) {
    values.insert(values.end(), gripper.f64.begin() + 2 * t, gripper.f64.begin() + 2 * t + 2);
    values.insert(values.end(), pos.f64.begin() + 3 * t, pos.f64.begin() + 3 * t + 3);
    // robosuite's axisangle2quat: x y z w, identity for a zero rotation.
    const double* v = &ori.f64[3 * t];
    const double angle = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (angle < 1e-12) {
      values.insert(values.end(), {0.0, 0.0, 0.0, 1.0});
    } else {
      const double s = std::sin(angle / 2) / angle;
      values.insert(values.end(), {v[0] * s, v[1] * s, v[2] * s, std::cos(angle / 2)});
    }
  }
  return Array::float64({n, kLiberoRobotStateDim}, std::move(values));
}

void flip_image_rows(Array& image) {
  const size_t rank = image.shape.size();
  if (rank < 3) throw std::invalid_argument("flip_image_rows: not an image " + image.shape_string());
  const size_t height = image.shape[rank - 3];
  const size_t row = image.shape[rank - 2] * image.shape[rank - 1];
  const size_t frames = height == 0 || row == 0 ? 0 : image.element_count() / (height * row);
  auto flip = [&](auto& values) {
    for (size_t f = 0; f < frames; ++f) {
      auto frame = values.begin() + f * height * row;
      for (size_t r = 0; r < height / 2; ++r) {
        std::swap_ranges(frame + r * row, frame + (r + 1) * row, frame + (height - 1 - r) * row);
      }
    }
  };
  if (image.is_image()) {
    flip(image.u8);
  } else {
    flip(image.f64);
  }
}

// ---- LiberoWriter ----------------------------------------------------------------------------

struct LiberoWriter::Impl {
  WriteOptions options;
  H5::H5File file;
  H5::Group data;
};

LiberoWriter::LiberoWriter(const std::string& path, const LiberoMeta& meta, WriteOptions options)
    : impl_(new Impl), path_(path), partial_path_(path + ".partial") {
  if (options.image_gzip_level < 1 || options.image_gzip_level > 9) {
    throw std::invalid_argument("LIBERO images are gzip-compressed: image_gzip_level must be 1..9");
  }
  std::string env_args = meta.env_args_json;
  if (env_args.empty()) {
    env_args = default_libero_env_args(meta);
  } else if (!nlohmann::json::parse(env_args, nullptr, false).is_object()) {
    throw std::invalid_argument("LIBERO env_args must be a JSON object, got: " +
                                env_args.substr(0, 80));
  }
  const nlohmann::json problem_info = {{"problem_name", meta.problem_info.problem_name},
                                       {"domain_name", meta.problem_info.domain_name},
                                       {"language_instruction",
                                        meta.problem_info.language_instruction}};
  impl_->options = options;
  impl_->file = create_partial_file(path_, partial_path_);
  try {
    impl_->data = impl_->file.createGroup("data");
    write_string_attr(impl_->data, "env_name", meta.env_name);
    write_string_attr(impl_->data, "problem_info", problem_info.dump());
    write_string_attr(impl_->data, "macros_image_convention", "opencv");  // we write upright
    write_string_attr(impl_->data, "bddl_file_name", meta.bddl_file_name);
    write_string_attr(impl_->data, "bddl_file_content", meta.bddl_file_content);
    write_string_attr(impl_->data, "env_args", env_args);
    write_string_attr(impl_->data, "tag", kLiberoTag);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot create dataset file '" + partial_path_ + "': " +
                             e.getDetailMsg());
  }
}

LiberoWriter::~LiberoWriter() {
  if (committed_) return;
  try {
    impl_->file.close();
  } catch (...) {
  }
  std::remove(partial_path_.c_str());
}

std::string LiberoWriter::write_demo(const LiberoDemo& demo) {
  if (committed_) throw std::logic_error("LiberoWriter: write_demo after commit");
  const std::string name = demo.name.empty() ? "demo_" + std::to_string(names_.size()) : demo.name;
  if (std::find(names_.begin(), names_.end(), name) != names_.end()) {
    throw std::invalid_argument("LiberoWriter: demo '" + name + "' was already written");
  }
  auto fail = [&](const std::string& what) { throw std::invalid_argument("demo " + name + ": " + what); };
  check_actions(name, demo.actions, kLiberoActionDim);
  const size_t n = demo.num_samples();
  if (demo.states.is_image() || demo.states.shape.size() != 2) {
    fail("states must be float64 [T, S], got " + demo.states.shape_string());
  }
  check_rows(name, "states", demo.states, n);

  std::vector<std::string> present;
  for (const auto& entry : demo.obs) present.push_back(entry.first);
  auto require_obs = [&](const std::string& key) -> const Array& {
    if (!demo.obs.count(key)) {
      fail("obs has no '" + key + "' (LIBERO files need it); it has: " + join(present));
    }
    return demo.obs.at(key);
  };
  size_t height = image_height_, width = image_width_;
  for (const auto& key : libero_image_keys()) {
    const Array& image = require_obs(key);
    if (!image.is_image() || !is_image_shape(image)) {
      fail("obs/" + key + " must be uint8 [T, H, W, 3], got " + image.shape_string() +
           (image.is_image() ? "" : " float64"));
    }
    check_rows(name, "obs/" + key, image, n);
    if (height == 0) {
      height = image.shape[1];
      width = image.shape[2];
    }
    if (image.shape[1] != height || image.shape[2] != width) {
      fail(fmt::format("obs/{} is {} but the file's images are {} x {} (one size per file)", key,
                       sizes_string(image), height, width));
    }
  }
  for (const auto& [key, dim] : libero_low_dim_keys()) {
    const Array& array = require_obs(key);
    if (array.is_image() || array.shape.size() != 2 || array.shape[1] != dim) {
      fail(fmt::format("obs/{} must be float64 [T, {}], got {}", key, dim, array.shape_string()));
    }
    check_rows(name, "obs/" + key, array, n);
  }
  for (const auto& [key, array] : demo.obs) check_rows(name, "obs/" + key, array, n);

  const Array robot_states = demo.robot_states.shape.empty() ? libero_robot_states(demo.obs)
                                                             : demo.robot_states;
  if (robot_states.is_image() || robot_states.shape.size() != 2 ||
      robot_states.shape[1] != kLiberoRobotStateDim) {
    fail("robot_states must be float64 [T, 9], got " + robot_states.shape_string());
  }
  check_rows(name, "robot_states", robot_states, n);

  check_reward_done_sizes(name, demo.rewards, demo.dones, n);
  std::vector<int64_t> rewards(n);
  for (size_t t = 0; t < n; ++t) {
    if (demo.rewards[t] != 0.0 && demo.rewards[t] != 1.0) {
      fail(fmt::format("rewards must be 0 or 1 (LIBERO stores uint8), found {} at step {}",
                       demo.rewards[t], t));
    }
    rewards[t] = static_cast<int64_t>(demo.rewards[t]);
  }
  for (size_t t = 0; t < n; ++t) {
    if (demo.dones[t] != (t + 1 == n ? 1 : 0)) {
      fail(fmt::format("dones must be 1 only at the last step (step {} of {} is {})", t, n,
                       demo.dones[t]));
    }
  }

  try {
    H5::Group g = impl_->data.createGroup(name);
    write_int_attr(g, "num_samples", static_cast<int64_t>(n));
    if (!demo.model_file.empty()) write_string_attr(g, "model_file", demo.model_file);
    write_f64_array_attr(g, "init_state", demo.states.row(0));
    H5::Group obs = g.createGroup("obs");
    for (const auto& [key, array] : demo.obs) {
      write_array(obs, key, array, impl_->options.image_gzip_level);
    }
    write_array(g, "actions", demo.actions, 0);
    write_array(g, "states", demo.states, 0);
    write_array(g, "robot_states", robot_states, 0);
    write_int_vector(g, "rewards", rewards, H5::PredType::STD_U8LE);
    write_int_vector(g, "dones", demo.dones, H5::PredType::STD_U8LE);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("writing " + name + " to '" + partial_path_ + "' failed: " +
                             e.getDetailMsg() + " (disk full?)");
  }
  image_height_ = height;
  image_width_ = width;
  names_.push_back(name);
  total_ += n;
  return name;
}

void LiberoWriter::commit() {
  if (committed_) return;
  try {
    write_int_attr(impl_->data, "num_demos", static_cast<int64_t>(names_.size()));
    write_int_attr(impl_->data, "total", static_cast<int64_t>(total_));
    impl_->data.close();
  } catch (const H5::Exception& e) {
    throw std::runtime_error("finishing '" + partial_path_ + "' failed: " + e.getDetailMsg());
  }
  close_and_rename(impl_->file, partial_path_, path_);
  committed_ = true;
}

// ---- LiberoReader ----------------------------------------------------------------------------

struct LiberoReader::Impl {
  H5::H5File file;
  H5::Group data;

  H5::Group demo(const std::string& name) const { return data.openGroup(name); }
};

LiberoReader::LiberoReader(const std::string& path) : impl_(new Impl), path_(path) {
  impl_->file = open_dataset_file(path);
  H5::Group& data = impl_->data;
  try {
    data = impl_->file.openGroup("data");
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot open the data group of '" + path + "': " + e.getDetailMsg());
  }
  demo_names_ = list_demos(data, path);
  check_demos_agree(data, demo_names_, path);
  try {
    auto string_attr = [&](const char* name) {
      return data.attrExists(name) ? read_string_attr(data, name) : std::string();
    };
    info_.tag = string_attr("tag");
    const std::string problem_info = string_attr("problem_info");
    const DemoInfo first =
        demo_names_.empty() ? DemoInfo{} : read_demo_info(data, demo_names_.front(), path);
    const Layout layout =
        layout_from(data.attrExists("problem_info"), info_.tag, first.datasets.count(kAgentview));
    if (layout != Layout::Libero) {
      throw std::invalid_argument(mismatch_message(
          path, robomimic_kind(demo_names_.empty() ? nullptr : &first), Layout::Libero, ""));
    }
    info_.meta.env_name = string_attr("env_name");
    info_.meta.problem_info = parse_problem_info(problem_info, path);
    info_.meta.bddl_file_name = string_attr("bddl_file_name");
    info_.meta.bddl_file_content = string_attr("bddl_file_content");
    info_.meta.env_args_json = string_attr("env_args");
    info_.image_convention = string_attr("macros_image_convention");
    if (!info_.image_convention.empty() && info_.image_convention != "opengl" &&
        info_.image_convention != "opencv") {
      throw std::runtime_error("'" + path + "': unknown macros_image_convention '" +
                               info_.image_convention + "' (expected opengl or opencv)");
    }
    info_.num_demos = data.attrExists("num_demos")
                          ? static_cast<size_t>(read_int_attr(data, "num_demos"))
                          : demo_names_.size();
    if (data.attrExists("total")) {
      info_.total = static_cast<size_t>(read_int_attr(data, "total"));
    } else {
      for (const auto& name : demo_names_) info_.total += num_samples(name);
    }
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read the data attributes of '" + path + "': " +
                             e.getDetailMsg());
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    if (what.find(path) != std::string::npos) throw;
    throw std::runtime_error("'" + path + "': data " + what);  // an attribute of the wrong type
  }
}

LiberoReader::~LiberoReader() = default;

DemoInfo LiberoReader::demo_info(const std::string& demo) const {
  require_demo(demo_names_, demo, path_);
  return read_demo_info(impl_->data, demo, path_);
}

std::size_t LiberoReader::num_samples(const std::string& demo) const {
  return demo_info(demo).num_samples;
}

Array LiberoReader::read_array(const std::string& demo, const std::string& dataset) const {
  require_demo(demo_names_, demo, path_);
  Array array;
  try {
    array = read_dataset(open_demo_dataset(impl_->demo(demo), demo, dataset, path_),
                         demo + "/" + dataset);
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read " + demo + "/" + dataset + " of '" + path_ +
                             "' (corrupt?): " + e.getDetailMsg());
  }
  if (flips_images() && dataset.rfind("obs/", 0) == 0 && is_image_obs(dataset, array)) {
    flip_image_rows(array);
  }
  return array;
}

Array LiberoReader::read_frames(const std::string& demo, const std::string& image_key,
                                std::size_t t0, std::size_t t1) const {
  require_demo(demo_names_, demo, path_);
  const std::string dataset = "obs/" + image_key;
  Array frames;
  try {
    const H5::DataSet ds = open_demo_dataset(impl_->demo(demo), demo, dataset, path_);
    const auto shape = dataset_shape(ds);
    if (dtype_name(ds) != "uint8" || shape.size() != 4 || shape[3] != 3) {
      throw std::invalid_argument(demo + "/" + dataset + " of '" + path_ +
                                  "' is not an image (" + dtype_name(ds) + " " +
                                  shape_to_string(shape) + ", expected uint8 [T, H, W, 3])");
    }
    frames = read_dataset_rows(ds, t0, t1, demo + "/" + dataset + " of '" + path_ + "'");
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read " + demo + "/" + dataset + " of '" + path_ +
                             "' (corrupt?): " + e.getDetailMsg());
  }
  if (flips_images()) flip_image_rows(frames);
  return frames;
}

Array LiberoReader::read_frame(const std::string& demo, const std::string& image_key,
                               std::size_t t) const {
  Array frame = read_frames(demo, image_key, t, t + 1);
  frame.shape.erase(frame.shape.begin());
  return frame;
}

LiberoDemo LiberoReader::read_demo(const std::string& name, const ReadOptions& options) const {
  require_demo(demo_names_, name, path_);
  LiberoDemo demo;
  demo.name = name;
  H5::Group g;
  std::vector<std::string> obs_present;
  try {
    g = impl_->demo(name);
    if (g.attrExists("model_file")) demo.model_file = read_string_attr(g, "model_file");
    if (g.attrExists("init_state")) demo.init_state = read_f64_array_attr(g, "init_state");
    if (options.obs) {
      if (!link_exists(g, "obs") || !is_group(g, "obs")) {
        throw std::invalid_argument(name + " of '" + path_ + "' has no 'obs' group; it has: " +
                                    join(child_names(g)));
      }
      obs_present = child_names(g.openGroup("obs"));
    }
  } catch (const H5::Exception& e) {
    throw std::runtime_error("cannot read " + name + " of '" + path_ + "': " + e.getDetailMsg());
  }
  demo.actions = read_array(name, "actions");
  demo.states = read_array(name, "states");
  if (link_exists(g, "robot_states")) demo.robot_states = read_array(name, "robot_states");
  auto read_f64 = [&](const std::string& key) {
    try {
      return read_dataset_f64(open_demo_dataset(g, name, key, path_), name + "/" + key);
    } catch (const H5::Exception& e) {
      throw std::runtime_error("cannot read " + name + "/" + key + " of '" + path_ +
                               "' (corrupt?): " + e.getDetailMsg());
    }
  };
  demo.rewards = read_f64("rewards");
  for (double d : read_f64("dones")) demo.dones.push_back(static_cast<int64_t>(d));
  if (options.obs) {
    const std::vector<std::string>& keys = options.obs_keys.empty() ? obs_present : options.obs_keys;
    for (const auto& key : keys) {
      if (std::find(obs_present.begin(), obs_present.end(), key) == obs_present.end()) {
        throw std::invalid_argument("no observation key '" + key + "' in " + name + "/obs of '" +
                                    path_ + "'; the keys are: " + join(obs_present));
      }
      demo.obs[key] = read_array(name, "obs/" + key);
    }
  }
  return demo;
}

}  // namespace qwm::envs::dataset
