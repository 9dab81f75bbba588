// `qwm info F.hdf5`: what a demonstration file holds, read without loading the arrays. Robomimic
// layout: demos, lengths, keys and shapes, success, filter keys, env_args. LIBERO layout (the pixel
// tasks): env_name, instruction, image convention, demos, lengths, image and low-dim keys.
#include <fmt/format.h>

#include <algorithm>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>

#include "envs/dataset/hdf5_dataset.h"
#include "envs/dataset/libero_dataset.h"
#include "tools/command_registry.h"

namespace {

namespace dataset = qwm::envs::dataset;
using dataset::DatasetReader;
using dataset::DemoInfo;

struct InfoOptions {
  std::string path;
  bool json = false;
  bool per_demo = false;
};

std::string shape_without_rows(const std::vector<size_t>& shape) {
  std::string out = "[N";
  for (size_t i = 1; i < shape.size(); ++i) out += ", " + std::to_string(shape[i]);
  return out + "]";
}

// A demo is successful if its last reward is positive (sparse tasks) or its "success" attribute
// says so (files written with `qwm collect --all`). LIBERO's rewards are uint8.
bool demo_succeeded(const DatasetReader& reader, const DemoInfo& info) {
  if (info.int_attrs.count("success")) return info.int_attrs.at("success") != 0;
  if (!info.datasets.count("rewards") || info.num_samples == 0) return false;
  const auto rewards = reader.read_array(info.name, "rewards");
  if (rewards.is_image()) return !rewards.u8.empty() && rewards.u8.back() > 0;
  return !rewards.f64.empty() && rewards.f64.back() > 0;
}

struct Lengths {
  size_t successes = 0, min = 0, max = 0, sum = 0;
  double mean = 0.0;
};

Lengths demo_lengths(const DatasetReader& reader, const std::vector<DemoInfo>& infos) {
  Lengths l;
  for (size_t i = 0; i < infos.size(); ++i) {
    const size_t n = infos[i].num_samples;
    l.min = i == 0 ? n : std::min(l.min, n);
    l.max = std::max(l.max, n);
    l.sum += n;
    l.successes += demo_succeeded(reader, infos[i]) ? 1 : 0;
  }
  l.mean = infos.empty() ? 0.0 : double(l.sum) / infos.size();
  return l;
}

// A JSON attribute as JSON; a string that is not JSON as itself; null when empty.
nlohmann::json json_or_string(const std::string& text) {
  if (text.empty()) return nullptr;
  auto json = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  return json.is_discarded() ? nlohmann::json(text) : json;
}

// LIBERO layout: the pixel tasks' demonstration files.
void run_libero_info(const InfoOptions& o, const DatasetReader& reader,
                     const std::vector<DemoInfo>& infos) {
  const dataset::LiberoReader libero(o.path);
  const auto& file = libero.info();
  const Lengths l = demo_lengths(reader, infos);
  const size_t demos = infos.size();
  // Image keys (uint8 [N, H, W, 3] under obs/) and every other dataset, as in the first demo.
  std::map<std::string, std::vector<size_t>> images;
  std::map<std::string, std::pair<std::string, std::string>> low_dim;
  if (!infos.empty()) {
    for (const auto& [key, shape] : infos.front().datasets) {
      const std::string& dtype = infos.front().dtypes.at(key);
      if (key.rfind("obs/", 0) == 0 && dtype == "uint8" && shape.size() == 4) {
        images[key.substr(4)] = {shape[1], shape[2], shape[3]};
      } else {
        low_dim[key] = {shape_without_rows(shape), dtype};
      }
    }
  }
  const std::string convention = file.image_convention.empty() ? "opencv" : file.image_convention;
  const std::string convention_note =
      libero.flips_images() ? "stored upside down, flipped on read" : "stored upright";
  if (o.json) {
    const auto& problem = file.meta.problem_info;
    nlohmann::json out = {
        {"path", o.path},
        {"layout", "libero"},
        {"env_name", file.meta.env_name},
        {"instruction", problem.language_instruction},
        {"problem_info", {{"problem_name", problem.problem_name},
                          {"domain_name", problem.domain_name},
                          {"language_instruction", problem.language_instruction}}},
        {"image_convention", convention},
        {"tag", file.tag},
        {"demos", demos},
        {"expected_demos", dataset::kLiberoDemosPerTask},
        {"total", file.total},
        {"successes", l.successes},
        {"length", {{"min", l.min}, {"mean", l.mean}, {"max", l.max}}},
        {"bddl_file_name", file.meta.bddl_file_name},
        {"env_args", json_or_string(file.meta.env_args_json)}};
    out["images"] = nlohmann::json::object();
    for (const auto& [key, hwc] : images) out["images"][key] = hwc;
    for (const auto& [key, shape_dtype] : low_dim) {
      out["keys"][key] = {{"shape", shape_dtype.first}, {"dtype", shape_dtype.second}};
    }
    if (o.per_demo) {
      for (const auto& info : infos) {
        out["per_demo"].push_back({{"name", info.name},
                                   {"num_samples", info.num_samples},
                                   {"success", demo_succeeded(reader, info)}});
      }
    }
    std::cout << out.dump(2) << "\n";
    return;
  }
  const std::string expected =
      demos == dataset::kLiberoDemosPerTask
          ? ""
          : fmt::format(" (LIBERO expects {})", dataset::kLiberoDemosPerTask);
  std::cout << fmt::format("{}: layout libero, {} demos{}, {} samples\n", o.path, demos, expected,
                           file.total);
  std::cout << fmt::format("env_name: {}\n", file.meta.env_name.empty() ? "(none)" : file.meta.env_name);
  std::cout << fmt::format("instruction: \"{}\"\n", file.meta.problem_info.language_instruction);
  std::cout << fmt::format("image convention: {} ({})\n", convention, convention_note);
  std::cout << fmt::format("successful demos: {}/{}\n", l.successes, demos);
  std::cout << fmt::format("demo length: min {} mean {:.1f} max {}\n", l.min, l.mean, l.max);
  std::cout << "image keys (H x W x C, uint8):" << (images.empty() ? " none" : "") << "\n";
  for (const auto& [key, hwc] : images) {
    std::cout << fmt::format("  obs/{:<30} {} x {} x {}\n", key, hwc[0], hwc[1], hwc[2]);
  }
  std::cout << "low-dim datasets per demo (shape, dtype):\n";
  for (const auto& [key, shape_dtype] : low_dim) {
    std::cout << fmt::format("  {:<34} {:<18} {}\n", key, shape_dtype.first, shape_dtype.second);
  }
  if (!file.meta.bddl_file_name.empty()) {
    std::cout << fmt::format("bddl file: {}\n", file.meta.bddl_file_name);
  }
  const auto env_args = json_or_string(file.meta.env_args_json);
  std::cout << "env_args: " << (env_args.is_null() ? std::string("(none)") : env_args.dump(2))
            << "\n";
  if (o.per_demo) {
    for (const auto& info : infos) {
      std::cout << fmt::format("  {:<10} {:>5} samples  {}\n", info.name, info.num_samples,
                               demo_succeeded(reader, info) ? "success" : "failure");
    }
  }
}

void run_info(const InfoOptions& o) {
  DatasetReader reader(o.path);
  const auto& names = reader.demo_names();
  std::vector<DemoInfo> infos;
  infos.reserve(names.size());
  for (const auto& name : names) infos.push_back(reader.demo_info(name));
  if (dataset::detect_layout(reader) == dataset::Layout::Libero) {
    run_libero_info(o, reader, infos);
    return;
  }

  const Lengths l = demo_lengths(reader, infos);
  const size_t successes = l.successes, min_length = l.min, max_length = l.max;
  const double mean_length = l.mean;
  // Keys, shapes and dtypes as stored in the first demo ("N" = per-demo length).
  std::map<std::string, std::pair<std::string, std::string>> keys;
  if (!infos.empty()) {
    for (const auto& [key, shape] : infos.front().datasets) {
      keys[key] = {shape_without_rows(shape), infos.front().dtypes.at(key)};
    }
  }
  std::map<std::string, size_t> filter_sizes;
  for (const auto& key : reader.filter_keys()) filter_sizes[key] = reader.filter(key).size();
  const nlohmann::json env_args_json = json_or_string(reader.env_args_json());

  if (o.json) {
    nlohmann::json out = {{"path", o.path},
                          {"layout", "robomimic"},
                          {"demos", names.size()},
                          {"total", reader.total()},
                          {"successes", successes},
                          {"length", {{"min", min_length}, {"mean", mean_length}, {"max", max_length}}},
                          {"env_args", env_args_json}};
    for (const auto& [key, shape_dtype] : keys) {
      out["keys"][key] = {{"shape", shape_dtype.first}, {"dtype", shape_dtype.second}};
    }
    out["filter_keys"] = nlohmann::json::object();
    for (const auto& [key, size] : filter_sizes) out["filter_keys"][key] = size;
    if (o.per_demo) {
      for (const auto& info : infos) {
        out["per_demo"].push_back({{"name", info.name},
                                   {"num_samples", info.num_samples},
                                   {"success", demo_succeeded(reader, info)}});
      }
    }
    std::cout << out.dump(2) << "\n";
    return;
  }
  std::cout << fmt::format("{}: {} demos, {} samples\n", o.path, names.size(), reader.total());
  std::cout << fmt::format("successful demos: {}/{}\n", successes, names.size());
  std::cout << fmt::format("demo length: min {} mean {:.1f} max {}\n", min_length, mean_length,
                           max_length);
  std::cout << "datasets per demo (shape, dtype):\n";
  for (const auto& [key, shape_dtype] : keys) {
    std::cout << fmt::format("  {:<34} {:<18} {}\n", key, shape_dtype.first, shape_dtype.second);
  }
  std::cout << "filter keys (mask/):" << (filter_sizes.empty() ? " none" : "") << "\n";
  for (const auto& [key, size] : filter_sizes) {
    std::cout << fmt::format("  {:<20} {} demos\n", key, size);
  }
  std::cout << "env_args: "
            << (env_args_json.is_null() ? std::string("(none)") : env_args_json.dump(2)) << "\n";
  if (o.per_demo) {
    for (const auto& info : infos) {
      std::cout << fmt::format("  {:<10} {:>5} samples  {}\n", info.name, info.num_samples,
                               demo_succeeded(reader, info) ? "success" : "failure");
    }
  }
}

qwm::cli::Command info_command(
    "info",
    "describe a demonstration file (Robomimic or LIBERO HDF5 layout): demos, lengths, keys, filter "
    "keys / instruction and images",
    [](CLI::App& cmd) {
      auto options = std::make_shared<InfoOptions>();
      cmd.add_option("file", options->path, "HDF5 file (Robomimic or LIBERO layout)")->required();
      cmd.add_flag("--json", options->json, "print JSON instead of text");
      cmd.add_flag("--demos", options->per_demo, "also list every demo with its length and success");
      cmd.callback([options] { run_info(*options); });
    });

}  // namespace
