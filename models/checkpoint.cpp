#include "models/checkpoint.h"

#include <caffe2/serialize/inline_container.h>
#include <caffe2/serialize/istream_adapter.h>
#include <torch/csrc/jit/serialization/import_read.h>
#include <torch/serialize.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "models/atomic_file.h"
#include "models/detail/json_options.h"
#include "models/zip_check.h"

namespace qwm::models {

namespace {

constexpr const char* kMagic = "QWMMODEL1";
constexpr int kFormatVersion = 1;

uint64_t fnv1a64(const char* data, size_t size) {
  uint64_t hash = 1469598103934665603ULL;
  for (size_t i = 0; i < size; ++i) {
    hash ^= static_cast<unsigned char>(data[i]);
    hash *= 1099511628211ULL;
  }
  return hash;
}

std::string shape_text(const std::vector<int64_t>& shape) {
  std::string text = "[";
  for (size_t i = 0; i < shape.size(); ++i) text += (i ? ", " : "") + std::to_string(shape[i]);
  return text + "]";
}

// Parameters then buffers, in module order.
std::vector<std::pair<std::string, torch::Tensor>> module_tensors(const torch::nn::Module& module) {
  std::vector<std::pair<std::string, torch::Tensor>> tensors;
  for (const auto& item : module.named_parameters(/*recurse=*/true))
    tensors.emplace_back(item.key(), item.value());
  for (const auto& item : module.named_buffers(/*recurse=*/true))
    tensors.emplace_back(item.key(), item.value());
  return tensors;
}

TensorEntry entry_of(const std::string& name, const torch::Tensor& t) {
  return {name, t.sizes().vec(), std::string(c10::toString(t.scalar_type()))};
}

// torch::pickle_load(payload) through a stream that refuses reads past the end: pickle_load's
// in-memory reader copies whatever range the zip reader asks for, and on a corrupt archive that
// range runs past the buffer (a heap overflow in libtorch 1.13; tests/fuzz/fuzz_checkpoint).
c10::IValue decode_payload(const std::vector<char>& payload) {
  std::istringstream stream(std::string(payload.begin(), payload.end()));
  caffe2::serialize::PyTorchStreamReader reader(
      std::make_unique<caffe2::serialize::IStreamAdapter>(&stream));
  return torch::jit::readArchiveAndTensors("data", /*pickle_prefix=*/"", /*tensor_prefix=*/"",
                                           c10::nullopt, c10::nullopt, c10::nullopt, reader);
}

struct ParsedHeader {
  CheckpointHeader header;
  std::streamoff payload_offset = 0;
};

ParsedHeader parse_header(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec))
    throw std::runtime_error("model checkpoint '" + path + "' does not exist");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open model checkpoint '" + path + "' for reading");
  std::string magic, length_line;
  if (!std::getline(in, magic) || magic != kMagic)
    throw std::runtime_error("'" + path + "' is not a QWM model checkpoint (expected first line '" +
                             kMagic + "')");
  if (!std::getline(in, length_line))
    throw std::runtime_error("model checkpoint '" + path + "' is truncated (no header length)");
  size_t header_bytes = 0;
  try {
    size_t used = 0;
    header_bytes = std::stoul(length_line, &used);
    if (used != length_line.size() || header_bytes == 0 || header_bytes > (64u << 20))
      throw std::invalid_argument("bad length");
  } catch (const std::exception&) {
    throw std::runtime_error("model checkpoint '" + path + "' is corrupt (bad header length '" +
                             length_line + "')");
  }
  std::string text(header_bytes, '\0');
  in.read(text.data(), static_cast<std::streamsize>(header_bytes));
  if (static_cast<size_t>(in.gcount()) != header_bytes)
    throw std::runtime_error("model checkpoint '" + path + "' is truncated (header has " +
                             std::to_string(in.gcount()) + " of " + std::to_string(header_bytes) +
                             " bytes)");
  if (in.get() != '\n')
    throw std::runtime_error("model checkpoint '" + path + "' is corrupt (no newline after header)");
  ParsedHeader parsed;
  parsed.payload_offset = in.tellg();
  CheckpointHeader& h = parsed.header;
  try {
    const nlohmann::json json = nlohmann::json::parse(text);
    detail::require_integers<int>(json.at("format_version"), "format_version");
    h.format_version = json.at("format_version").get<int>();
    h.kind = json.at("kind").get<std::string>();
    h.options = json.at("options");
    for (const auto& t : json.at("tensors")) {
      detail::require_integers<std::vector<int64_t>>(t.at("shape"), "tensors.shape");
      h.tensors.push_back({t.at("name").get<std::string>(), t.at("shape").get<std::vector<int64_t>>(),
                           t.at("dtype").get<std::string>()});
    }
    detail::require_integers<uint64_t>(json.at("payload_bytes"), "payload_bytes");
    h.payload_bytes = json.at("payload_bytes").get<uint64_t>();
    h.payload_checksum = std::stoull(json.at("payload_fnv1a64").get<std::string>(), nullptr, 16);
  } catch (const std::exception& e) {
    throw std::runtime_error("model checkpoint '" + path + "' has a corrupt header: " + e.what());
  }
  if (h.format_version != kFormatVersion)
    throw std::runtime_error("model checkpoint '" + path + "' has format version " +
                             std::to_string(h.format_version) + ", this build reads version " +
                             std::to_string(kFormatVersion));
  return parsed;
}

}  // namespace

void save_module(const torch::nn::Module& module, const std::string& path, const std::string& kind,
                 const nlohmann::json& options) {
  c10::Dict<std::string, at::Tensor> dict;
  nlohmann::json tensors = nlohmann::json::array();
  for (const auto& [name, tensor] : module_tensors(module)) {
    const TensorEntry e = entry_of(name, tensor);
    tensors.push_back({{"name", e.name}, {"shape", e.shape}, {"dtype", e.dtype}});
    dict.insert(name, tensor.detach().to(torch::kCPU).contiguous());
  }
  const std::vector<char> payload = torch::pickle_save(c10::IValue(dict));
  char checksum[17];
  std::snprintf(checksum, sizeof(checksum), "%016llx",
                static_cast<unsigned long long>(fnv1a64(payload.data(), payload.size())));
  const nlohmann::json header = {{"format_version", kFormatVersion},
                                 {"kind", kind},
                                 {"options", options},
                                 {"tensors", tensors},
                                 {"payload_bytes", payload.size()},
                                 {"payload_fnv1a64", std::string(checksum)}};
  const std::string header_text = header.dump();

  const std::filesystem::path target(path);
  if (target.has_parent_path()) {
    std::error_code ec;
    std::filesystem::create_directories(target.parent_path(), ec);
  }
  AtomicFile file(path);
  const std::string preamble = std::string(kMagic) + "\n" + std::to_string(header_text.size()) + "\n" + header_text + "\n";
  file.write(preamble.data(), preamble.size());
  file.write(payload.data(), payload.size());
  file.commit();
}

CheckpointHeader read_checkpoint_header(const std::string& path) { return parse_header(path).header; }

void load_module(torch::nn::Module& module, const std::string& path, const std::string& kind) {
  const ParsedHeader parsed = parse_header(path);
  const CheckpointHeader& h = parsed.header;
  if (h.kind != kind)
    throw std::runtime_error("model checkpoint '" + path + "' holds a " + h.kind +
                             ", expected a " + kind);
  const auto tensors = module_tensors(module);
  std::vector<std::string> differences;
  for (const auto& [name, tensor] : tensors) {
    const TensorEntry want = entry_of(name, tensor);
    const auto found = std::find_if(h.tensors.begin(), h.tensors.end(),
                                    [&](const TensorEntry& e) { return e.name == want.name; });
    if (found == h.tensors.end()) {
      differences.push_back("'" + name + "' missing from the file");
    } else if (found->shape != want.shape) {
      differences.push_back("'" + name + "' is " + shape_text(found->shape) + " in the file, " +
                            shape_text(want.shape) + " in the module");
    } else if (found->dtype != want.dtype) {
      differences.push_back("'" + name + "' is " + found->dtype + " in the file, " + want.dtype +
                            " in the module");
    }
  }
  for (const auto& e : h.tensors) {
    const bool known = std::any_of(tensors.begin(), tensors.end(),
                                   [&](const auto& item) { return item.first == e.name; });
    if (!known) differences.push_back("'" + e.name + "' in the file is not in the module");
  }
  if (!differences.empty()) {
    std::string text;
    const size_t shown = std::min<size_t>(differences.size(), 4);
    for (size_t i = 0; i < shown; ++i) text += (i ? "; " : "") + differences[i];
    if (differences.size() > shown)
      text += "; and " + std::to_string(differences.size() - shown) + " more";
    throw std::runtime_error("model checkpoint '" + path + "' (" + h.kind +
                             ") does not match the module: " + text +
                             " (were the options different when it was saved?)");
  }

  std::ifstream in(path, std::ios::binary);
  in.seekg(parsed.payload_offset);
  std::vector<char> payload(h.payload_bytes);
  in.read(payload.data(), static_cast<std::streamsize>(payload.size()));
  if (static_cast<uint64_t>(in.gcount()) != h.payload_bytes)
    throw std::runtime_error("model checkpoint '" + path + "' is truncated: tensor data has " +
                             std::to_string(in.gcount()) + " of " +
                             std::to_string(h.payload_bytes) + " bytes");
  if (fnv1a64(payload.data(), payload.size()) != h.payload_checksum)
    throw std::runtime_error("model checkpoint '" + path +
                             "' is corrupt: tensor data checksum mismatch");
  try {  // the payload is a LibTorch zip: checked before LibTorch parses it (models/zip_check.h)
    check_zip_bytes(payload.data(), payload.size(), path);
  } catch (const ZipCheckError& e) {
    throw std::runtime_error("model checkpoint '" + path + "' is corrupt: tensor data (a zip archive): " + e.detail());
  }
  c10::IValue loaded;
  try {
    loaded = decode_payload(payload);
  } catch (const c10::Error& e) {
    throw std::runtime_error("model checkpoint '" + path + "' is corrupt: cannot decode tensors (" +
                             e.what_without_backtrace() + ")");
  } catch (const std::exception& e) {
    throw std::runtime_error("model checkpoint '" + path + "' is corrupt: cannot decode tensors (" +
                             e.what() + ")");
  }
  if (!loaded.isGenericDict())
    throw std::runtime_error("model checkpoint '" + path +
                             "' is corrupt: tensor data is not a dictionary");
  const c10::impl::GenericDict dict = loaded.toGenericDict();
  torch::NoGradGuard no_grad;
  for (const auto& [name, tensor] : tensors) {
    const auto it = dict.find(c10::IValue(name));
    if (it == dict.end() || !it->value().isTensor())
      throw std::runtime_error("model checkpoint '" + path + "' is corrupt: tensor '" + name +
                               "' listed in the header is missing from the data");
    const at::Tensor source = it->value().toTensor();
    if (!source.sizes().equals(tensor.sizes()) || source.scalar_type() != tensor.scalar_type())
      throw std::runtime_error("model checkpoint '" + path + "' is corrupt: tensor '" + name +
                               "' differs from its header entry");
    torch::Tensor(tensor).copy_(source);
  }
}

namespace {

template <class Holder, class Options>
Holder load_typed(const std::string& path) {
  using Impl = typename Holder::ContainedType;
  const CheckpointHeader h = read_checkpoint_header(path);
  if (h.kind != Impl::kKind)
    throw std::runtime_error("model checkpoint '" + path + "' holds a " + h.kind +
                             ", expected a " + Impl::kKind);
  Options options;
  try {
    from_json(h.options, options);
  } catch (const std::exception& e) {
    throw std::runtime_error("model checkpoint '" + path + "' has invalid options: " + e.what());
  }
  Holder model(options);
  load_module(*model, path, Impl::kKind);
  return model;
}

}  // namespace

MLP load_mlp(const std::string& path) { return load_typed<MLP, MLPOptions>(path); }
StackedMLP load_stacked_mlp(const std::string& path) {
  return load_typed<StackedMLP, StackedMLPOptions>(path);
}
CriticEnsemble load_critic_ensemble(const std::string& path) {
  return load_typed<CriticEnsemble, CriticEnsembleOptions>(path);
}
GaussianActor load_gaussian_actor(const std::string& path) {
  return load_typed<GaussianActor, GaussianActorOptions>(path);
}
FlowPolicy load_flow_policy(const std::string& path) {
  return load_typed<FlowPolicy, FlowPolicyOptions>(path);
}
EditPolicy load_edit_policy(const std::string& path) {
  return load_typed<EditPolicy, EditPolicyOptions>(path);
}
ValueNet load_value_net(const std::string& path) {
  return load_typed<ValueNet, ValueNetOptions>(path);
}
DynamicsModel load_dynamics(const std::string& path) {
  return load_typed<DynamicsModel, DynamicsModelOptions>(path);
}

VideoWorldModel load_video_world_model(const std::string& path) {
  return load_typed<VideoWorldModel, VideoWorldModelOptions>(path);
}

}  // namespace qwm::models
