#pragma once
// Internal to envs/dataset: the HDF5 helpers shared by the Robomimic layout (hdf5_dataset.cpp)
// and the LIBERO layout (libero_dataset.cpp). Not part of the API: include the layout headers.
#include <H5Cpp.h>

#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "envs/dataset/hdf5_dataset.h"

namespace qwm::envs::dataset::detail {

// The HDF5 library prints its error stack to stderr by default; our messages say it all.
void silence_hdf5();

std::string join(const std::vector<std::string>& items);  // "a, b" or "(none)"
std::string shape_to_string(const std::vector<std::size_t>& shape);  // "[N, 7]"
std::vector<hsize_t> to_hsize(const std::vector<std::size_t>& shape);

bool link_exists(const H5::Group& group, const std::string& name);
std::vector<std::string> child_names(const H5::Group& group);
bool is_group(const H5::Group& parent, const std::string& name);
// demo_<integer> sorts by the integer; anything else after, by name.
std::vector<std::string> sorted_demo_names(std::vector<std::string> names);

// ---- files -----------------------------------------------------------------------------------

// Creates `partial_path` (truncating it) after checking that the folder of `final_path` exists.
H5::H5File create_partial_file(const std::string& final_path, const std::string& partial_path);
// Closes the file and renames `partial_path` onto `final_path`.
void close_and_rename(H5::H5File& file, const std::string& partial_path,
                      const std::string& final_path);
// Opens a dataset file read-only: runtime_error naming the path when it is missing, not HDF5,
// corrupt, or has no `data` group.
H5::H5File open_dataset_file(const std::string& path);
// The groups under `data`, in demo order.
std::vector<std::string> list_demos(const H5::Group& data, const std::string& path);
// invalid_argument naming the demo and listing (up to 10 of) the ones that exist.
void require_demo(const std::vector<std::string>& names, const std::string& name,
                  const std::string& path);

// ---- attributes ------------------------------------------------------------------------------

void write_string_attr(H5::H5Object& object, const std::string& name, const std::string& value);
void write_int_attr(H5::H5Object& object, const std::string& name, int64_t value);
void write_f64_array_attr(H5::H5Object& object, const std::string& name,
                          const std::vector<double>& values);
std::string read_string_attr(const H5::H5Object& object, const std::string& name);
int64_t read_int_attr(const H5::H5Object& object, const std::string& name);
std::vector<double> read_f64_array_attr(const H5::H5Object& object, const std::string& name);
// Scalar integer attributes of `object` (e.g. num_samples, success).
std::map<std::string, int64_t> read_int_attrs(const H5::H5Object& object);

// ---- datasets --------------------------------------------------------------------------------

// Images (UInt8) are written one frame per chunk and gzip-compressed when gzip_level > 0;
// float64 arrays are written raw.
void write_array(H5::Group& group, const std::string& name, const Array& array, int gzip_level);
// A 1-D dataset of `values` stored as `file_type` (e.g. STD_I64LE, STD_U8LE).
void write_int_vector(H5::Group& group, const std::string& name,
                      const std::vector<int64_t>& values, const H5::PredType& file_type);

std::vector<std::size_t> dataset_shape(const H5::DataSet& ds);
std::string dtype_name(const H5::DataSet& ds);  // "float64", "uint8", "int64", "string", ...
// uint8 datasets are read as UInt8 arrays, every other numeric type as Float64.
Array read_dataset(const H5::DataSet& ds, const std::string& where);
// Rows [t0, t1) of the first dimension (a hyperslab: only those chunks are read).
Array read_dataset_rows(const H5::DataSet& ds, std::size_t t0, std::size_t t1,
                        const std::string& where);
// Any numeric dataset as doubles (uint8 rewards / dones in LIBERO's files).
std::vector<double> read_dataset_f64(const H5::DataSet& ds, const std::string& where);
std::vector<std::string> read_string_dataset(const H5::DataSet& ds, const std::string& where);
// The dataset at `dataset` ("obs/object") inside `demo_group`; invalid_argument naming the
// missing piece and what exists beside it.
H5::DataSet open_demo_dataset(const H5::Group& demo_group, const std::string& demo,
                              const std::string& dataset, const std::string& path);
// Every dataset under `group`, keyed by its path relative to `group`.
void visit_datasets(const H5::Group& group, const std::string& prefix,
                    const std::function<void(const std::string&, const H5::DataSet&)>& visit);
// Shapes, dtypes and integer attributes of data/<name>, loading no array.
DemoInfo read_demo_info(const H5::Group& data, const std::string& name, const std::string& path);
// Every demo's datasets have the first demo's dtype and per-step shape (all but the rows), for the
// keys both hold: a merged or damaged file whose demos disagree (an image stream of another size in
// one demo) is refused at open, naming the demo and the key, instead of resized or trained on.
void check_demos_agree(const H5::Group& data, const std::vector<std::string>& names, const std::string& path);

// ---- validation (one-line std::invalid_argument messages naming the demo) --------------------

// `array` has n rows and holds as many values as its shape says.
void check_rows(const std::string& demo, const std::string& what, const Array& array, size_t n);
// float64 [n, A] (A == action_dim when action_dim > 0), every value finite and in [-1, 1].
void check_actions(const std::string& demo, const Array& actions, size_t action_dim = 0);
void check_reward_done_sizes(const std::string& demo, const std::vector<double>& rewards,
                             const std::vector<int64_t>& dones, size_t n);

}  // namespace qwm::envs::dataset::detail
