#pragma once
// Demonstration files of the pixel tasks in LIBERO's HDF5 layout (LIBERO's
// scripts/create_dataset.py; docs/datasets.md "LIBERO layout"):
//
//   data            attrs: env_name, problem_info (JSON: problem_name, domain_name,
//                          language_instruction), macros_image_convention ("opengl" = images
//                          stored upside down, as LIBERO does; "opencv" = upright, as we write),
//                          bddl_file_name, bddl_file_content, env_args (JSON: type, env_name,
//                          problem_name, bddl_file, env_kwargs), num_demos, total, tag "libero-v1"
//   data/demo_<i>   attrs: num_samples, model_file (MJCF XML), init_state (states row 0, f64)
//     obs/agentview_rgb, obs/eye_in_hand_rgb   [T, H, W, 3] uint8, one frame per gzip chunk
//     obs/gripper_states [T, 2]  obs/joint_states [T, 7]  obs/ee_states [T, 6] (pos + axis-angle)
//     obs/ee_pos [T, 3]          obs/ee_ori [T, 3] (axis-angle)                        float64
//     actions [T, 7] f64 in [-1, 1]   states [T, S] f64 (flattened MuJoCo state)
//     robot_states [T, 9] f64 (gripper_states, ee_pos, ee quaternion x y z w)
//     rewards [T] uint8, dones [T] uint8 (1 only at the last step), as LIBERO stores them
//
// There is no next_obs group: the next observation is the next row. The reader returns images
// upright whatever the file's convention, and reads single frames or frame ranges without loading
// the demo. Errors are one-line: std::runtime_error for file problems, std::invalid_argument for a
// bad demo, a missing key, or a file of the other layout.
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "envs/dataset/hdf5_dataset.h"

namespace qwm::envs::dataset {

// ---- layouts ---------------------------------------------------------------------------------

enum class Layout { Robomimic, Libero };
const char* layout_name(Layout layout);  // "robomimic", "libero"

// LIBERO when `data` has a problem_info attribute or tag "libero-v1", or the first demo has
// obs/agentview_rgb; Robomimic otherwise.
Layout detect_layout(const DatasetReader& reader);
Layout detect_layout(const std::string& path);
// std::invalid_argument unless the file has the `expected` layout, e.g. "'F' is a robomimic
// low-dim file, but task libero_28 needs a LIBERO pixel file (obs/agentview_rgb, ...)".
void require_layout(const DatasetReader& reader, Layout expected, const std::string& task);
void require_layout(const std::string& path, Layout expected, const std::string& task);

// ---- keys and metadata ---------------------------------------------------------------------

inline constexpr const char* kLiberoTag = "libero-v1";
inline constexpr std::size_t kLiberoDemosPerTask = 50;  // LIBERO's own check; not enforced here
const std::vector<std::string>& libero_image_keys();    // agentview_rgb, eye_in_hand_rgb
// gripper_states 2, joint_states 7, ee_states 6, ee_pos 3, ee_ori 3 (the obs keys LIBERO writes).
const std::vector<std::pair<std::string, std::size_t>>& libero_low_dim_keys();
inline constexpr std::size_t kLiberoActionDim = 7;
inline constexpr std::size_t kLiberoRobotStateDim = 9;

struct LiberoProblemInfo {
  std::string problem_name;          // e.g. "libero_kitchen_tabletop_manipulation"
  std::string domain_name;           // e.g. "robosuite"
  std::string language_instruction;  // "close the top drawer of the cabinet"
};

// The file-level attributes the writer takes.
struct LiberoMeta {
  std::string env_name;  // e.g. "KITCHEN_SCENE5_close_the_top_drawer_of_the_cabinet"
  LiberoProblemInfo problem_info;
  std::string bddl_file_name, bddl_file_content;
  // JSON; empty = default_libero_env_args(*this). Must be a JSON object when given.
  std::string env_args_json;
};

// LIBERO's env_args: {"type": 1, "env_name", "problem_name", "bddl_file", "env_kwargs": {}}.
std::string default_libero_env_args(const LiberoMeta& meta);

// The file-level attributes as read.
struct LiberoFileInfo {
  LiberoMeta meta;               // env_args_json as stored
  std::string image_convention;  // "opencv" or "opengl" ("" when absent: taken as opencv)
  std::string tag;               // "libero-v1" or ""
  std::size_t num_demos = 0;     // the num_demos attribute, or the demos present when absent
  std::size_t total = 0;         // the total attribute, or the sum of num_samples
};

// One demonstration, all arrays in memory.
struct LiberoDemo {
  std::string name;        // "demo_<i>"; the writer assigns it when empty
  std::string model_file;  // MJCF XML of the scene; may be empty
  Array states;            // [T, S] float64
  Array actions;           // [T, 7] float64
  // [T, 9] float64. Writing: when empty the writer fills it from obs (gripper_states, ee_pos,
  // ee_ori as a quaternion x y z w), as LIBERO's get_robot_state_vector does.
  Array robot_states;
  std::vector<double> rewards;       // T values, 0 or 1 (stored uint8)
  std::vector<int64_t> dones;        // T values, 1 only at the last step (stored uint8)
  std::map<std::string, Array> obs;  // libero_image_keys() and libero_low_dim_keys(), [T, ...]
  std::vector<double> init_state;    // read only: the init_state attribute (writing: states row 0)

  std::size_t num_samples() const { return actions.rows(); }
};

// robot_states from LIBERO's obs keys: [T, 9] = gripper_states, ee_pos, quat(ee_ori) (x y z w).
Array libero_robot_states(const std::map<std::string, Array>& obs);

// ---- writer ----------------------------------------------------------------------------------

// Writes `<path>.partial` and renames onto `path` in commit(), as DatasetWriter. Images are
// written upright with macros_image_convention "opencv", one frame per chunk, gzip-compressed
// (options.image_gzip_level 1..9). Any number of demos may be written (LIBERO's own files hold 50).
class LiberoWriter {
 public:
  LiberoWriter(const std::string& path, const LiberoMeta& meta, WriteOptions options = {});
  ~LiberoWriter();
  LiberoWriter(const LiberoWriter&) = delete;
  LiberoWriter& operator=(const LiberoWriter&) = delete;

  // Validates the demo (every array T rows; actions [T, 7] finite in [-1, 1]; both image keys
  // uint8 [T, H, W, 3] with one H x W across the file; the low-dim keys with their widths;
  // rewards 0/1; dones 1 only at the last step) and writes data/<name>. Returns the name used.
  std::string write_demo(const LiberoDemo& demo);
  // Writes data.attrs num_demos and total, closes and renames onto the final path.
  void commit();

  std::size_t demos_written() const { return names_.size(); }
  const std::vector<std::string>& demo_names() const { return names_; }
  std::size_t total_samples() const { return total_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_, partial_path_;
  std::vector<std::string> names_;
  std::size_t total_ = 0;
  std::size_t image_height_ = 0, image_width_ = 0;  // set by the first demo
  bool committed_ = false;
};

// ---- reader ----------------------------------------------------------------------------------

class LiberoReader {
 public:
  // std::runtime_error naming the path when it is missing, not HDF5 or has no `data` group;
  // std::invalid_argument when it is a Robomimic-layout file.
  explicit LiberoReader(const std::string& path);
  ~LiberoReader();
  LiberoReader(const LiberoReader&) = delete;
  LiberoReader& operator=(const LiberoReader&) = delete;

  const std::string& path() const { return path_; }
  const LiberoFileInfo& info() const { return info_; }
  const std::string& instruction() const { return info_.meta.problem_info.language_instruction; }
  // True when the file stores images upside down ("opengl"): every image read is flipped back.
  bool flips_images() const { return info_.image_convention == "opengl"; }
  // Demo names ordered by their integer index.
  const std::vector<std::string>& demo_names() const { return demo_names_; }
  DemoInfo demo_info(const std::string& demo) const;
  std::size_t num_samples(const std::string& demo) const;

  // The whole demo. options.obs = false skips obs; options.obs_keys (non-empty) reads only those
  // obs keys (e.g. the low-dim ones, leaving images on disk); next_obs is ignored (LIBERO has none).
  LiberoDemo read_demo(const std::string& demo, const ReadOptions& options = {}) const;
  // One dataset by its path in the demo group ("actions", "obs/agentview_rgb"); images upright.
  Array read_array(const std::string& demo, const std::string& dataset) const;
  // Frames [t0, t1) of one image key ("agentview_rgb"), [t1 - t0, H, W, 3] upright, reading only
  // those frames' chunks. std::out_of_range outside the demo; invalid_argument for a key that is
  // missing or not an image.
  Array read_frames(const std::string& demo, const std::string& image_key, std::size_t t0,
                    std::size_t t1) const;
  // Frame t as [H, W, 3].
  Array read_frame(const std::string& demo, const std::string& image_key, std::size_t t) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_;
  std::vector<std::string> demo_names_;
  LiberoFileInfo info_;
};

// The language instruction of a LIBERO file (problem_info), "" when the file has none.
std::string libero_instruction(const DatasetReader& reader);

// Reverses the rows of every frame of an image array [T, H, W, C] (or [H, W, C]) in place: the
// opengl <-> opencv image convention.
void flip_image_rows(Array& image);

}  // namespace qwm::envs::dataset
