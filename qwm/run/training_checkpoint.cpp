#include "qwm/run/training_checkpoint.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <filesystem>

#include "models/atomic_file.h"
#include "models/zip_check.h"

namespace fs = std::filesystem;

namespace qwm {

void save_training_checkpoint(const std::string& path,
                              const std::function<void(torch::serialize::OutputArchive&)>& write_body) {
  torch::serialize::OutputArchive archive;
  write_body(archive);
  const auto folder = fs::path(path).parent_path();
  if (!folder.empty()) fs::create_directories(folder);
  save_archive_atomically(archive, path);
}

void read_training_checkpoint(const std::string& path, const std::string& command,
                              const std::function<void(torch::serialize::InputArchive&)>& read_entries) {
  torch::serialize::InputArchive archive;
  try {
    models::load_checked_archive(archive, path);
    read_entries(archive);
  } catch (const models::ZipCheckError& e) {  // our zip check: the first bad entry (docs/reliability.md)
    throw std::runtime_error(fmt::format("{} checkpoint {}", command, e.what()));
  } catch (const std::exception&) {  // c10::Error, and torch::jit::ErrorReport from a damaged code/ record
    throw std::runtime_error(fmt::format("'{}' is missing, corrupt or not a {} checkpoint", path, command));
  }
}

bool has_magic(const torch::Tensor& entry, int64_t magic) {
  return entry.numel() == 1 && entry.item<int64_t>() == magic;
}

void load_training_state(const std::string& path, const std::string& command, const std::function<void()>& load) {
  try {
    load();
  } catch (const c10::Error& e) {
    throw std::runtime_error(
        fmt::format("{} checkpoint '{}' does not match these options: {}", command, path, e.what_without_backtrace()));
  }
}

}  // namespace qwm
