// libFuzzer target: the LIBERO-layout HDF5 reader of the pixel tasks. The input is written to a
// temp file and read
//   1. by envs::dataset::LiberoReader (envs/dataset/libero_dataset.h): the file's attributes, and
//      for the first demos demo_info, read_demo and one frame of each camera;
//   2. by qwm::load_libero_pixel_demos (qwm/pixel_trainer.h) for task libero_28, as `qwm train`
//      reads its offline demos: every demo checked against the file's layout and the task, the
//      images resized to 16 px.
// Documented answer to bad input: std::runtime_error, std::invalid_argument or std::out_of_range.
//
// QWM_FUZZ_WRITE_SEEDS=<dir>: writes the seed corpus (small valid libero_28 files written by our
// LiberoWriter, as `qwm collect` writes them) to <dir> and exits.
#include <torch/torch.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include "envs/dataset/libero_dataset.h"
#include "envs/pixel_tasks.h"
#include "fuzz_hdf5.h"
#include "qwm/pixel_trainer.h"

namespace {

namespace dataset = qwm::envs::dataset;

// A demo of n steps with h x w images: every key the reader and the pixel loader want.
dataset::LiberoDemo seed_demo(size_t n, size_t h, size_t w) {
  dataset::LiberoDemo demo;
  auto values = [n](size_t width, double scale) {
    std::vector<double> v;
    for (size_t t = 0; t < n; ++t)
      for (size_t j = 0; j < width; ++j) v.push_back(scale * (static_cast<double>(t) - static_cast<double>(j) / 7));
    return dataset::Array::float64({n, width}, v);
  };
  demo.actions = values(7, 0.1);
  demo.states = values(10, 1);
  for (const auto& [key, width] : dataset::libero_low_dim_keys()) demo.obs[key] = values(width, 0.01);
  for (const auto& key : dataset::libero_image_keys()) {
    std::vector<uint8_t> pixels(n * h * w * 3);
    for (size_t i = 0; i < pixels.size(); ++i) pixels[i] = static_cast<uint8_t>(i * 37 + key.size());
    demo.obs[key] = dataset::Array::uint8({n, h, w, 3}, pixels);
  }
  demo.rewards.assign(n, 0.0);
  demo.rewards.back() = 1.0;
  demo.dones.assign(n, 0);
  demo.dones.back() = 1;
  demo.model_file = "<mujoco model=\"kitchen\"/>";
  return demo;
}

void write_seed(const std::string& path, const std::vector<size_t>& lengths, size_t h, size_t w, int gzip) {
  const auto& task = qwm::envs::pixel_task_info("libero_28");
  dataset::LiberoMeta meta;
  meta.env_name = task.env_name();
  meta.problem_info = {task.problem_name, "robosuite", task.instruction};
  meta.bddl_file_name = task.bddl_file_name();
  meta.bddl_file_content = task.bddl_content();
  dataset::WriteOptions options;
  options.image_gzip_level = gzip;
  dataset::LiberoWriter writer(path, meta, options);
  for (size_t n : lengths) writer.write_demo(seed_demo(n, h, w));
  writer.commit();
}

void write_seeds(const std::string& dir) {
  std::filesystem::create_directories(dir);
  write_seed(dir + "/two_demos_8px.hdf5", {3, 2}, 8, 8, 4);
  write_seed(dir + "/one_demo_4x6px.hdf5", {2}, 4, 6, 1);
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  torch::set_num_threads(1);
  qwm::fuzz::init_hdf5();
  if (const char* dir = std::getenv("QWM_FUZZ_WRITE_SEEDS")) {
    write_seeds(dir);
    std::exit(0);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string path = qwm::fuzz::temp_path("libero.hdf5");
  qwm::fuzz::write_file(path, data, size);
  qwm::fuzz::expect_documented<std::runtime_error, std::invalid_argument, std::out_of_range>("LiberoReader", [&] {
    const dataset::LiberoReader reader(path);
    reader.instruction();
    const auto& names = reader.demo_names();
    for (size_t i = 0; i < std::min<size_t>(names.size(), 2); ++i) {
      reader.demo_info(names[i]);
      const auto demo = reader.read_demo(names[i]);
      if (demo.num_samples() == 0) continue;
      for (const auto& key : dataset::libero_image_keys()) reader.read_frame(names[i], key, 0);
    }
  });
  qwm::fuzz::close_leaked_hdf5_objects("LiberoReader");
  qwm::fuzz::expect_documented<std::runtime_error, std::invalid_argument, std::out_of_range>(
      "load_libero_pixel_demos", [&] {
        qwm::PixelConfig pixel;
        pixel.image_size = 16;
        qwm::load_libero_pixel_demos(path, "libero_28", pixel);
      });
  qwm::fuzz::close_leaked_hdf5_objects("load_libero_pixel_demos");
  return 0;
}
