// `qwm info F.hdf5`: what a Robomimic-layout demonstration file holds (demos, lengths, keys and
// shapes, success, filter keys, env_args), read without loading the arrays.
#include <fmt/format.h>

#include <algorithm>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>

#include "envs/dataset/hdf5_dataset.h"
#include "tools/command_registry.h"

namespace {

using qwm::envs::dataset::DatasetReader;
using qwm::envs::dataset::DemoInfo;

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
// says so (files written with `qwm collect --all`).
bool demo_succeeded(const DatasetReader& reader, const DemoInfo& info) {
  if (info.int_attrs.count("success")) return info.int_attrs.at("success") != 0;
  if (!info.datasets.count("rewards") || info.num_samples == 0) return false;
  const auto rewards = reader.read_array(info.name, "rewards").f64;
  return !rewards.empty() && rewards.back() > 0;
}

void run_info(const InfoOptions& o) {
  DatasetReader reader(o.path);
  const auto& names = reader.demo_names();
  std::vector<DemoInfo> infos;
  infos.reserve(names.size());
  for (const auto& name : names) infos.push_back(reader.demo_info(name));

  size_t successes = 0, min_length = 0, max_length = 0, sum_length = 0;
  for (size_t i = 0; i < infos.size(); ++i) {
    const size_t n = infos[i].num_samples;
    min_length = i == 0 ? n : std::min(min_length, n);
    max_length = std::max(max_length, n);
    sum_length += n;
    successes += demo_succeeded(reader, infos[i]) ? 1 : 0;
  }
  const double mean_length = infos.empty() ? 0.0 : double(sum_length) / infos.size();
  // Keys, shapes and dtypes as stored in the first demo ("N" = per-demo length).
  std::map<std::string, std::pair<std::string, std::string>> keys;
  if (!infos.empty()) {
    for (const auto& [key, shape] : infos.front().datasets) {
      keys[key] = {shape_without_rows(shape), infos.front().dtypes.at(key)};
    }
  }
  std::map<std::string, size_t> filter_sizes;
  for (const auto& key : reader.filter_keys()) filter_sizes[key] = reader.filter(key).size();
  const std::string env_args = reader.env_args_json();
  nlohmann::json env_args_json = nullptr;
  if (!env_args.empty()) {
    env_args_json = nlohmann::json::parse(env_args, nullptr, /*allow_exceptions=*/false);
    if (env_args_json.is_discarded()) env_args_json = env_args;  // not JSON: show the raw string
  }

  if (o.json) {
    nlohmann::json out = {{"path", o.path},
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
    "info", "describe a demonstration file (Robomimic HDF5 layout): demos, lengths, keys, filter keys",
    [](CLI::App& cmd) {
      auto options = std::make_shared<InfoOptions>();
      cmd.add_option("file", options->path, "HDF5 file (Robomimic layout)")->required();
      cmd.add_flag("--json", options->json, "print JSON instead of text");
      cmd.add_flag("--demos", options->per_demo, "also list every demo with its length and success");
      cmd.callback([options] { run_info(*options); });
    });

}  // namespace
