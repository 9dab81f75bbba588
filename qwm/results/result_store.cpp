#include "qwm/results/result_store.h"

#include <fmt/format.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "models/atomic_file.h"
#include "qwm/learning_curves.h"

namespace fs = std::filesystem;
using nlohmann::json;

namespace qwm::results {

std::string result_path(const std::string& store, const std::string& study, const std::string& task,
                        const std::string& system, int64_t seed) {
  return (fs::path(store) / study / task / system / fmt::format("s{}.json", seed)).string();
}

namespace {

json to_json(const InputFile& file) { return {{"path", file.path}, {"checksum", file.checksum}}; }

json to_json(const FinalEvaluation& final_eval) {
  const auto& r = final_eval.result;
  return {{"episodes", r.episodes}, {"successes", r.successes}, {"success_rate", r.success_rate},
          {"wilson", {r.wilson_low, r.wilson_high}}, {"mean_length", r.mean_length},
          {"seed", final_eval.seed}, {"episode_success", r.episode_success}};
}

// Reads fields of one JSON object, naming the source and the field in every error.
class Reader {
 public:
  Reader(const json& object, std::string where) : object_(object), where_(std::move(where)) {
    if (!object_.is_object()) fail("", "an object");
  }
  template <class T>
  T get(const std::string& key) const {
    if (!object_.contains(key)) fail(key, "present");
    try {
      return object_.at(key).get<T>();
    } catch (const json::exception&) {
      fail(key, "of the right type");
    }
  }
  Reader child(const std::string& key) const { return Reader(at(key), where_ + "." + key); }
  const json& at(const std::string& key) const {
    if (!object_.contains(key)) fail(key, "present");
    return object_.at(key);
  }
  [[noreturn]] void fail(const std::string& key, const std::string& what) const {
    throw std::runtime_error(fmt::format("{}: field '{}' must be {}", where_, key.empty() ? "(top)" : key, what));
  }

 private:
  const json& object_;
  std::string where_;
};

InputFile read_input(const Reader& r) { return {r.get<std::string>("path"), r.get<std::string>("checksum")}; }

}  // namespace

std::string to_json_text(const RunResult& r) {
  json curve = json::array();
  for (const auto& p : r.curve) curve.push_back({{"env_steps", p.env_steps}, {"success", p.success}, {"episodes", p.episodes}});
  const json out{{"format", "qwm-result-1"}, {"study", r.study}, {"task", r.task}, {"system", r.system},
                 {"seed", r.seed}, {"commit", r.commit}, {"env_steps", r.env_steps}, {"curve", curve},
                 {"final", to_json(r.final_eval)}, {"data", to_json(r.data)}, {"world_model", to_json(r.world_model)},
                 {"wall_seconds", r.wall_seconds}, {"load", {{"mean", r.load_mean}, {"max", r.load_max}}},
                 {"slots", r.slots}, {"threads", r.threads}, {"finished_at", r.finished_at}, {"host", r.host},
                 {"config", r.config}};
  return out.dump(1) + "\n";
}

RunResult from_json_text(const std::string& text, const std::string& source) {
  json parsed;
  try {
    parsed = json::parse(text);
  } catch (const json::exception& e) {
    throw std::runtime_error(fmt::format("{}: not a JSON result ({})", source, e.what()));
  }
  const Reader top(parsed, source);
  if (top.get<std::string>("format") != "qwm-result-1") top.fail("format", "\"qwm-result-1\"");
  RunResult r;
  r.study = top.get<std::string>("study");
  r.task = top.get<std::string>("task");
  r.system = top.get<std::string>("system");
  r.seed = top.get<int64_t>("seed");
  r.commit = top.get<std::string>("commit");
  r.config = top.get<std::string>("config");
  r.env_steps = top.get<int64_t>("env_steps");
  r.data = read_input(top.child("data"));
  r.world_model = read_input(top.child("world_model"));
  const auto& curve = top.at("curve");
  if (!curve.is_array()) top.fail("curve", "an array");
  for (size_t i = 0; i < curve.size(); ++i) {
    const Reader p(curve[i], fmt::format("{}.curve[{}]", source, i));
    r.curve.push_back({p.get<int64_t>("env_steps"), p.get<double>("success"), p.get<int>("episodes")});
  }
  const auto f = top.child("final");
  auto& e = r.final_eval.result;
  e.episodes = f.get<int>("episodes");
  e.successes = f.get<int>("successes");
  e.success_rate = f.get<double>("success_rate");
  const auto wilson = f.get<std::vector<double>>("wilson");
  if (wilson.size() != 2) f.fail("wilson", "[low, high]");
  e.wilson_low = wilson[0];
  e.wilson_high = wilson[1];
  e.mean_length = f.get<double>("mean_length");
  e.episode_success = f.get<std::vector<int>>("episode_success");
  r.final_eval.seed = f.get<uint64_t>("seed");
  if (static_cast<int>(e.episode_success.size()) != e.episodes ||
      std::count(e.episode_success.begin(), e.episode_success.end(), 1) != e.successes)
    f.fail("episode_success", "one 0/1 outcome per episode, summing to successes");
  r.wall_seconds = top.get<double>("wall_seconds");
  const auto load = top.child("load");
  r.load_mean = load.get<double>("mean");
  r.load_max = load.get<double>("max");
  r.slots = top.get<int>("slots");
  r.threads = top.get<int>("threads");
  r.finished_at = top.get<std::string>("finished_at");
  r.host = top.get<std::string>("host");
  return r;
}

void write_result(const std::string& path, const RunResult& result) {
  fs::create_directories(fs::path(path).parent_path());
  write_file_atomically(path, to_json_text(result));
}

RunResult read_result(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(fmt::format("cannot read result '{}'", path));
  std::ostringstream text;
  text << in.rdbuf();
  return from_json_text(text.str(), path);
}

bool has_result(const std::string& path) {
  if (!fs::exists(path)) return false;
  read_result(path);  // a damaged record is an error, not a missing one: it would be run again silently
  return true;
}

std::vector<RunResult> read_study(const std::string& store, const std::string& study) {
  const fs::path root = fs::path(store) / study;
  std::vector<std::string> paths;
  if (fs::is_directory(root))
    for (const auto& entry : fs::recursive_directory_iterator(root))
      if (entry.is_regular_file() && entry.path().extension() == ".json") paths.push_back(entry.path().string());
  std::sort(paths.begin(), paths.end());
  std::vector<RunResult> out;
  for (const auto& path : paths) out.push_back(read_result(path));
  return out;
}

namespace {
constexpr uint64_t fnv_offset = 14695981039346656037ull, fnv_prime = 1099511628211ull;
uint64_t fnv1a(const char* bytes, size_t size, uint64_t hash) {
  for (size_t i = 0; i < size; ++i) hash = (hash ^ static_cast<unsigned char>(bytes[i])) * fnv_prime;
  return hash;
}
}  // namespace

std::string file_checksum(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(fmt::format("cannot read '{}' to checksum it", path));
  uint64_t hash = fnv_offset;
  std::vector<char> buffer(1 << 20);
  while (in.read(buffer.data(), static_cast<std::streamsize>(buffer.size())) || in.gcount() > 0)
    hash = fnv1a(buffer.data(), static_cast<size_t>(in.gcount()), hash);
  return fmt::format("fnv1a64:{:016x}", hash);
}

std::string text_checksum(const std::string& text) {
  return fmt::format("fnv1a64:{:016x}", fnv1a(text.data(), text.size(), fnv_offset));
}

std::vector<CurvePoint> read_eval_curve(const std::string& run_dir, int episodes) {
  std::vector<CurvePoint> curve;
  for (const auto& row : read_metrics(run_dir))
    if (row.metric == "eval_success_rate") curve.push_back({row.env_steps, row.value, episodes});
  return curve;
}

double training_wall_seconds(const std::string& run_dir) {
  double total = 0, last = 0;
  for (const auto& row : read_metrics(run_dir)) {
    if (row.metric != "wall_seconds") continue;
    if (row.value < last) total += last;  // a resumed process started its clock again
    last = row.value;
  }
  return total + last;
}

}  // namespace qwm::results
