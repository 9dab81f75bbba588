#pragma once
// Demonstration datasets in Robomimic's HDF5 layout (docs/datasets.md):
//
//   data                      attrs: total (sum of num_samples), env_args (JSON string)
//   data/demo_<i>             attrs: num_samples, model_file (MJCF XML; absent in Robomimic's
//                                    low-dim files)
//     states   [N, S] f64     actions [N, 7] f64 in [-1, 1]
//     rewards  [N]    f64     dones   [N] int64 (1 on success and at the last step)
//     obs/<key>, next_obs/<key>: low-dim [N, d] f64; images [N, H, W, 3] uint8 (HWC)
//   mask/<filter_key>         1-D array of demo names (fixed-length byte strings as Robomimic
//                             writes them; variable-length strings are read too)
//
// The reader opens files written by this writer and files written by Robomimic / h5py itself;
// it opens LIBERO-layout files too (envs/dataset/libero_dataset.h reads them properly).
// Errors are std::runtime_error (file problems) or std::invalid_argument (a missing key,
// demo or filter key: the message names it and lists the ones that exist).
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace qwm::envs::dataset {

// A row-major N-d array: float64 values, or uint8 for images.
struct Array {
  enum class Type { Float64, UInt8 };
  Type type = Type::Float64;
  std::vector<std::size_t> shape;
  std::vector<double> f64;       // used when type == Float64
  std::vector<std::uint8_t> u8;  // used when type == UInt8

  static Array float64(std::vector<std::size_t> shape, std::vector<double> values);
  static Array uint8(std::vector<std::size_t> shape, std::vector<std::uint8_t> values);
  std::size_t rows() const { return shape.empty() ? 0 : shape[0]; }
  std::size_t element_count() const;  // product of shape
  std::size_t row_size() const;       // element_count() / rows()
  bool is_image() const { return type == Type::UInt8; }
  // Row `i` of a Float64 array as a vector (throws for UInt8 or out of range).
  std::vector<double> row(std::size_t i) const;
  std::string shape_string() const;  // "[N, 7]"
};

// One demonstration, all arrays in memory.
struct Demo {
  std::string name;        // "demo_<i>"; the writer assigns it when empty
  std::string model_file;  // MJCF XML of the scene; may be empty
  Array states;            // [N, S]
  Array actions;           // [N, A]
  std::vector<double> rewards;
  std::vector<int64_t> dones;
  std::map<std::string, Array> obs, next_obs;  // key -> [N, ...]
  // Extra attributes of the demo group written as integers (e.g. "success" for `--all` files).
  std::map<std::string, int64_t> int_attrs;

  std::size_t num_samples() const { return actions.rows(); }
};

// Shapes and types of a stored demo, read without loading any array.
struct DemoInfo {
  std::string name;
  std::size_t num_samples = 0;
  bool has_model_file = false;
  std::map<std::string, std::vector<std::size_t>> datasets;  // "states", "obs/object", ...
  std::map<std::string, std::string> dtypes;                  // same keys: "float64", "uint8", ...
  std::map<std::string, int64_t> int_attrs;                   // integer attributes, incl. num_samples
};

struct ReadOptions {
  bool obs = true, next_obs = true;
  // When non-empty, only these obs/next_obs keys are read (the others are skipped, e.g. to
  // leave images on disk); a key missing from the file is an error that lists the keys present.
  std::vector<std::string> obs_keys;
};

struct WriteOptions {
  int image_gzip_level = 4;  // 0 = no compression; images compress ~5x, low-dim is left raw
};

// Writes to `<path>.partial` and renames onto `path` in commit(), so a crash or an exception
// never leaves a half-written file under the final name. Without commit() the partial file is
// deleted by the destructor.
class DatasetWriter {
 public:
  DatasetWriter(const std::string& path, const std::string& env_args_json, WriteOptions options = {});
  ~DatasetWriter();
  DatasetWriter(const DatasetWriter&) = delete;
  DatasetWriter& operator=(const DatasetWriter&) = delete;

  // Validates shapes (every array has num_samples rows, actions finite and in [-1, 1]) and
  // writes data/<name>. Returns the name used ("demo_<count>" when demo.name is empty).
  std::string write_demo(const Demo& demo);
  // mask/<key>: names must be demos already written.
  void write_filter_key(const std::string& key, const std::vector<std::string>& demo_names);
  // Writes data.attrs["total"], closes and renames onto the final path.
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
  bool committed_ = false;
};

class DatasetReader {
 public:
  // Throws std::runtime_error naming the path if it is missing, not HDF5, or has no `data` group.
  explicit DatasetReader(const std::string& path);
  ~DatasetReader();
  DatasetReader(const DatasetReader&) = delete;
  DatasetReader& operator=(const DatasetReader&) = delete;

  const std::string& path() const { return path_; }
  // Demo names ordered by their integer index (demo_2 before demo_10).
  const std::vector<std::string>& demo_names() const { return demo_names_; }
  // data.attrs["total"], or the sum of num_samples when the attribute is absent.
  std::size_t total() const;
  std::string env_args_json() const;  // "" when absent
  // A string attribute of the `data` group ("" when absent; runtime_error when not a string),
  // e.g. LIBERO's problem_info or tag.
  std::string data_string_attr(const std::string& name) const;
  bool has_data_attr(const std::string& name) const;
  std::vector<std::string> filter_keys() const;
  std::vector<std::string> filter(const std::string& key) const;
  DemoInfo demo_info(const std::string& name) const;
  Demo read_demo(const std::string& name, const ReadOptions& options = {}) const;
  // One dataset of a demo by its path inside the demo group ("actions", "obs/object").
  Array read_array(const std::string& demo, const std::string& dataset) const;
  // Rows [t0, t1) of one dataset (a hyperslab: only those chunks are read and decompressed, so
  // one image frame costs one frame). std::out_of_range when the rows are outside the dataset.
  Array read_rows(const std::string& demo, const std::string& dataset, std::size_t t0,
                  std::size_t t1) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_;
  std::vector<std::string> demo_names_;
  void require_demo(const std::string& name) const;
};

// Splits demo names into the standard filter keys: "train"/"valid" (valid_fraction of the
// demos, at least one when there are two or more, chosen by `seed`), "20_percent" (the first
// 20% by a seeded shuffle, at least one). Returned in key order.
std::map<std::string, std::vector<std::string>> standard_filter_keys(
    const std::vector<std::string>& demo_names, double valid_fraction = 0.1, uint64_t seed = 0);

// A demo named by the user: "7" is Robomimic's demo_7, any other text a name as it is.
std::string demo_name_of(const std::string& name_or_index);

// Adds filter key `key` (mask/<key>, the demo names as Robomimic's split scripts write them) to an
// existing file, in place. Every demo must be in the file; an existing key is an error unless
// `replace`. std::invalid_argument / std::runtime_error naming the file.
void add_filter_key(const std::string& path, const std::string& key, const std::vector<std::string>& demos,
                    bool replace = false);

}  // namespace qwm::envs::dataset
