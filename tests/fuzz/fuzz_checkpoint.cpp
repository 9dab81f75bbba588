// libFuzzer target: the checkpoint readers. Byte 0 of the input picks the reader (low 7 bits,
// modulo the number of readers); the rest is the file it reads:
//   - a model checkpoint (models/checkpoint.h): read_checkpoint_header or one of the typed loaders,
//   - a run checkpoint (qwm/run_folder.h load_run_checkpoint, written as <dir>/checkpoints/latest.pt)
//     whose body is read as the state trainer reads it: a replay buffer, or an RLPD agent and the
//     replay buffer.
// Documented answer to bad input: std::runtime_error with a one-line message.
//
// Two settings in the environment take the fuzzing past what guards our readers; the ctest run
// (label fuzz) sets neither:
//   QWM_FUZZ_REPAIR=1: when the high bit of byte 0 is set, every stored zip entry gets the CRC-32
//     of its bytes again, and a model checkpoint's header the payload size and FNV-1a checksum of
//     the payload that follows: a crafted file, whose mutated pickles pass the zip check and reach
//     the pickle walk (models/pickle_check.h) and LibTorch's decoding behind it, where LibTorch 1.13
//     has bugs of its own (docs/reliability.md, "Checked pickles"); the code/ source is left
//     alone unless QWM_FUZZ_REPAIR=code.
//   QWM_FUZZ_READERS=<name>,...: only those readers (the others' inputs are skipped).
//
// QWM_FUZZ_WRITE_SEEDS=<dir>: writes the seed corpus (tiny real checkpoints, one per reader) to
// <dir> and exits.
#include <torch/torch.h>
#include <zlib.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <memory>
#include <string>
#include <vector>

#include "fuzz_common.h"
#include "models/checkpoint.h"
#include "qwm/agent.h"
#include "qwm/replay.h"
#include "qwm/run_config.h"
#include "qwm/run_folder.h"

namespace {

namespace fs = std::filesystem;
using namespace qwm;

constexpr int64_t kStateDim = 3, kActionDim = 2;

RunConfig tiny_run_config() {
  RunConfig config;
  config.agent = "rlpd";
  config.critic.ensemble_size = 2;
  config.critic.hidden_sizes = {8};
  config.actor.hidden_sizes = {8};
  return config;
}

ReplayBuffer tiny_replay() { return ReplayBuffer(16, kStateDim, kActionDim, 0.5); }

void read_replay(torch::serialize::InputArchive& archive) { tiny_replay().load(archive); }

void read_agent_and_replay(torch::serialize::InputArchive& archive) {
  static const RunConfig config = tiny_run_config();
  auto agent = make_agent(config, kStateDim, kActionDim);
  agent->load(archive);
  tiny_replay().load(archive);
}

struct Reader {
  const char* name;
  bool run_checkpoint;
  std::function<void(const std::string& path)> read;  // path: the file, or the run folder
};

const std::vector<Reader>& readers() {
  using namespace qwm::models;
  static const std::vector<Reader> all = {
      {"header", false, [](const std::string& p) { read_checkpoint_header(p); }},
      {"mlp", false, [](const std::string& p) { load_mlp(p); }},
      {"stacked_mlp", false, [](const std::string& p) { load_stacked_mlp(p); }},
      {"critic_ensemble", false, [](const std::string& p) { load_critic_ensemble(p); }},
      {"gaussian_actor", false, [](const std::string& p) { load_gaussian_actor(p); }},
      {"flow_policy", false, [](const std::string& p) { load_flow_policy(p); }},
      {"edit_policy", false, [](const std::string& p) { load_edit_policy(p); }},
      {"value_net", false, [](const std::string& p) { load_value_net(p); }},
      {"dynamics", false, [](const std::string& p) { load_dynamics(p); }},
      {"video_world_model", false, [](const std::string& p) { load_video_world_model(p); }},
      {"run_replay", true, [](const std::string& dir) { load_run_checkpoint(dir, RunKind::State, read_replay); }},
      {"run_agent", true,
       [](const std::string& dir) { load_run_checkpoint(dir, RunKind::State, read_agent_and_replay); }},
  };
  return all;
}

bool selected(const Reader& reader) {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> out;
    const char* text = std::getenv("QWM_FUZZ_READERS");
    std::string list = text ? text : "";
    for (size_t start = 0; start < list.size();) {
      const size_t end = std::min(list.find(',', start), list.size());
      out.push_back(list.substr(start, end - start));
      start = end + 1;
    }
    return out;
  }();
  return names.empty() || std::find(names.begin(), names.end(), reader.name) != names.end();
}

// ---- repair ----------------------------------------------------------------------------------

uint64_t fnv1a64(const std::string& data) {
  uint64_t hash = 1469598103934665603ULL;
  for (unsigned char c : data) {
    hash ^= c;
    hash *= 1099511628211ULL;
  }
  return hash;
}

bool repair_code() {
  static const bool value = [] {
    const char* text = std::getenv("QWM_FUZZ_REPAIR");
    return text && std::string(text) == "code";
  }();
  return value;
}

uint32_t le(const std::string& b, size_t at, int bytes) {
  uint32_t value = 0;
  for (int i = bytes - 1; i >= 0; --i) value = value << 8 | static_cast<unsigned char>(b[at + static_cast<size_t>(i)]);
  return value;
}
void put_le32(std::string& b, size_t at, uint32_t value) {
  for (int i = 0; i < 4; ++i) b[at + static_cast<size_t>(i)] = static_cast<char>(value >> (8 * i) & 0xFF);
}

// Every stored entry of the zip that starts at `zip`, but the code/ source, gets the CRC-32 of its
// bytes, in the central directory and in its local header or data descriptor, so that mutations
// of a pickle pass the zip check and reach models/pickle_check.h and LibTorch (a crafted file).
// Crafted code/ source reaches LibTorch's TorchScript compiler, which crashes on it within a
// minute and which no check of ours covers (docs/reliability.md "Checked pickles"): QWM_FUZZ_REPAIR=code
// repairs those too. Records that do not parse are left as they are.
void repair_zip_crcs(std::string& b, size_t zip) {
  const std::string central("PK\1\2", 4), local("PK\3\4", 4), descriptor("PK\7\10", 4);
  for (size_t at = b.find(central, zip); at != std::string::npos && at + 46 <= b.size(); at = b.find(central, at + 4)) {
    const uint32_t method = le(b, at + 10, 2), size = le(b, at + 20, 4);
    const size_t header = zip + le(b, at + 42, 4);
    const std::string name = b.substr(at + 46, std::min<size_t>(le(b, at + 28, 2), b.size() - at - 46));
    const bool source = name.find("/code/") != std::string::npos && name.find("pkl") == std::string::npos;
    if (source && !repair_code()) continue;
    if (method != 0 || size == 0xFFFFFFFF || header + 30 > b.size() || b.compare(header, 4, local) != 0) continue;
    const size_t data = header + 30 + le(b, header + 26, 2) + le(b, header + 28, 2);
    if (data + size > b.size()) continue;
    const auto crc = static_cast<uint32_t>(crc32(0L, reinterpret_cast<const Bytef*>(b.data() + data), size));
    put_le32(b, at + 16, crc);
    if (le(b, header + 6, 2) & 0x8) {
      if (data + size + 8 <= b.size() && b.compare(data + size, 4, descriptor) == 0) put_le32(b, data + size + 4, crc);
    } else {
      put_le32(b, header + 14, crc);
    }
  }
}

// QWMMODEL1\n<N>\n<N bytes of JSON>\n<payload>: the payload zip's CRC-32s repaired, then
// payload_bytes and payload_fnv1a64 rewritten to match it. Anything that does not parse that far
// is left as it is.
std::string repair_model_checkpoint(const std::string& file) {
  const size_t first = file.find('\n');
  if (first == std::string::npos) return file;
  const size_t second = file.find('\n', first + 1);
  if (second == std::string::npos || second == first + 1 || second - first > 12) return file;
  size_t length = 0;
  for (size_t i = first + 1; i < second; ++i) {
    if (file[i] < '0' || file[i] > '9') return file;
    length = length * 10 + static_cast<size_t>(file[i] - '0');
  }
  if (length > file.size() || second + 1 + length + 1 > file.size()) return file;
  std::string payload = file.substr(second + 1 + length + 1);
  repair_zip_crcs(payload, 0);
  try {
    nlohmann::json header = nlohmann::json::parse(file.substr(second + 1, length));
    if (!header.is_object()) return file;
    char checksum[17];
    std::snprintf(checksum, sizeof(checksum), "%016llx",
                  static_cast<unsigned long long>(fnv1a64(payload)));
    header["payload_bytes"] = payload.size();
    header["payload_fnv1a64"] = std::string(checksum);
    const std::string text = header.dump();
    return file.substr(0, first + 1) + std::to_string(text.size()) + "\n" + text + "\n" + payload;
  } catch (const std::exception&) {
    return file;
  }
}

// ---- seeds -------------------------------------------------------------------------------------

std::string read_all(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write_seeds(const fs::path& dir) {
  using namespace qwm::models;
  fs::create_directories(dir);
  const std::string scratch = qwm::fuzz::temp_path("seeds");
  fs::create_directories(scratch);
  torch::manual_seed(0);
  const auto model_file = [&](const std::string& name, const std::function<void(const std::string&)>& save) {
    const std::string path = scratch + "/" + name + ".qwm";
    save(path);
    return read_all(path);
  };
  std::vector<std::pair<std::string, std::string>> files;  // reader name, file
  {
    MLPOptions o;
    o.input_dim = 3;
    o.hidden_sizes = {4};
    o.output_dim = 2;
    files.emplace_back("mlp", model_file("mlp", [&](const std::string& p) { save_model(MLP(o), p); }));
    files.emplace_back("header", files.back().second);
  }
  {
    StackedMLPOptions o;
    o.ensemble_size = 2;
    o.input_dim = 3;
    o.hidden_sizes = {4};
    files.emplace_back("stacked_mlp", model_file("stacked", [&](const std::string& p) { save_model(StackedMLP(o), p); }));
  }
  {
    CriticEnsembleOptions o;
    o.state_dim = 3;
    o.action_dim = 2;
    o.ensemble_size = 2;
    o.hidden_sizes = {4};
    files.emplace_back("critic_ensemble", model_file("critic", [&](const std::string& p) { save_model(CriticEnsemble(o), p); }));
  }
  {
    GaussianActorOptions o;
    o.state_dim = 3;
    o.action_dim = 2;
    o.hidden_sizes = {4};
    files.emplace_back("gaussian_actor", model_file("actor", [&](const std::string& p) { save_model(GaussianActor(o), p); }));
  }
  {
    FlowPolicyOptions o;
    o.state_dim = 3;
    o.action_dim = 2;
    o.time_embedding_dim = 4;
    o.blocks = 1;
    o.width = 4;
    files.emplace_back("flow_policy", model_file("flow", [&](const std::string& p) { save_model(FlowPolicy(o), p); }));
  }
  {
    EditPolicyOptions o;
    o.state_dim = 3;
    o.action_dim = 2;
    o.hidden_sizes = {4};
    files.emplace_back("edit_policy", model_file("edit", [&](const std::string& p) { save_model(EditPolicy(o), p); }));
  }
  {
    ValueNetOptions o;
    o.state_dim = 3;
    o.hidden_sizes = {4};
    files.emplace_back("value_net", model_file("value", [&](const std::string& p) { save_model(ValueNet(o), p); }));
  }
  {
    DynamicsModelOptions o;
    o.state_dim = 3;
    o.action_dim = 2;
    o.hidden_sizes = {4};
    o.gaussian = true;
    files.emplace_back("dynamics", model_file("dynamics", [&](const std::string& p) { save_model(DynamicsModel(o), p); }));
  }
  {
    VideoWorldModelOptions o;
    o.cameras = {"agentview_rgb"};
    o.autoencoder.image_size = 8;
    o.autoencoder.width = 2;
    o.autoencoder.downsamples = 1;
    o.autoencoder.latent_channels = 1;
    o.proprio_dim = 1;
    o.action_dim = 2;
    o.width = 2;
    o.condition_dim = 2;
    o.action_hidden = 2;
    o.groups = 1;
    files.emplace_back("video_world_model", model_file("vwm", [&](const std::string& p) { save_model(VideoWorldModel(o), p); }));
  }
  {
    // Run checkpoints as the state trainer writes them, with a few transitions in the replay.
    const RunConfig config = tiny_run_config();
    auto agent = make_agent(config, kStateDim, kActionDim);
    ReplayBuffer replay = tiny_replay();
    for (int i = 0; i < 3; ++i)
      replay.add(torch::rand({kStateDim}), torch::rand({kActionDim}), 0.5 * i, torch::rand({kStateDim}), i == 2);
    const auto run = [&](const std::string& name, bool with_agent) {
      const std::string dir = scratch + "/" + name;
      save_run_checkpoint(dir, RunKind::State, {3, 2, 1, {1.0}}, config, [&](torch::serialize::OutputArchive& a) {
        if (with_agent) agent->save(a);
        replay.save(a);
      });
      return read_all(run_checkpoint_path(dir));
    };
    files.emplace_back("run_replay", run("run_replay", false));
    files.emplace_back("run_agent", run("run_agent", true));
  }
  const auto& all = readers();
  size_t written = 0;
  for (const auto& [name, file] : files) {
    size_t index = 0;
    while (all[index].name != name) ++index;
    for (const bool repair : {false, true}) {
      const std::string seed = std::string(1, static_cast<char>(index | (repair ? 0x80 : 0))) + file;
      qwm::fuzz::write_file((dir / (name + (repair ? "_repaired" : ""))).string(), seed.data(), seed.size());
      ++written;
    }
  }
  fs::remove_all(scratch);
  std::printf("wrote %zu seeds to %s\n", written, dir.c_str());
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  torch::set_num_threads(1);
  if (const char* dir = std::getenv("QWM_FUZZ_WRITE_SEEDS")) {
    write_seeds(dir);
    std::exit(0);
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  static const std::string run_dir = qwm::fuzz::temp_path("run");
  static const std::string model_path = qwm::fuzz::temp_path("model.qwm");
  const auto& all = readers();
  const Reader& reader = all[(data[0] & 0x7F) % all.size()];
  if (!selected(reader)) return 0;
  std::string file(reinterpret_cast<const char*>(data) + 1, size - 1);
  static const bool repair = qwm::fuzz::env_flag("QWM_FUZZ_REPAIR") || repair_code();
  if (repair && (data[0] & 0x80)) {
    if (reader.run_checkpoint) repair_zip_crcs(file, 0);
    else file = repair_model_checkpoint(file);
  }
  std::string where = model_path;
  if (reader.run_checkpoint) {
    fs::create_directories(run_dir + "/checkpoints");
    where = run_dir;
    qwm::fuzz::write_file(run_checkpoint_path(run_dir), file.data(), file.size());
  } else {
    qwm::fuzz::write_file(model_path, file.data(), file.size());
  }
  qwm::fuzz::expect_documented<std::runtime_error>(reader.name, [&] { reader.read(where); });
  return 0;
}
