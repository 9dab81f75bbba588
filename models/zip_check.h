#pragma once
// Our own check of a zip archive before LibTorch parses it (docs/reliability.md, "Checked
// archives"). LibTorch 1.13 reads checkpoints, world-model payloads and TorchScript files with a
// miniz that checks no CRC-32, and trusts every size in the zip directory: a damaged file
// can crash its TorchScript importer or make it allocate 4 GB. The check walks what LibTorch's
// PyTorchStreamWriter writes:
//   - the end-of-central-directory record, and the zip64 end record and locator that the writer
//     always adds (MZ_ZIP_FLAG_WRITE_ZIP64);
//   - every central directory entry: no encryption, method stored or deflate (code/ records are
//     deflated), sizes and offsets inside the file, a deflated size within a sane bound;
//   - every entry's local header (its name, method and data inside the file, no two entries
//     overlapping) and its data descriptor's CRC-32;
//   - every entry's CRC-32 over its bytes (a deflated entry is inflated in chunks to count it);
//   - every pickle (data.pkl, constants.pkl, code/*.debug_pkl) walked as LibTorch's unpickler
//     would read it, against the storage records it names (models/pickle_check.h), since a
//     crafted file with matching CRC-32s still reaches LibTorch.
// A failure is one ZipCheckError naming the file and the first bad entry. Nothing is allocated
// in proportion to a size the file claims: reads are in fixed chunks and bounded by the file.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace torch::serialize {
class InputArchive;
}
namespace torch::jit {
struct Module;
}

namespace qwm::models {

// A deflated entry inflates to at most this many bytes (LibTorch deflates only its code/ text).
inline constexpr uint64_t kMaxDeflatedEntryBytes = uint64_t{64} << 20;
// The central directory is read whole; 64 MiB holds over a million entries (LibTorch writes one
// per tensor and code record: thousands).
inline constexpr uint64_t kMaxCentralDirectoryBytes = uint64_t{64} << 20;

class ZipCheckError : public std::runtime_error {
 public:
  // what(), one line: "'<label>' is corrupt: <detail>", or for a file that does not even start
  // as a zip (another kind of file) "'<label>' is not a zip archive: <detail>".
  ZipCheckError(const std::string& label, const std::string& detail, bool not_a_zip = false);
  const std::string& detail() const { return detail_; }  // "zip entry 'x' (3 of 9): ..."
  bool not_a_zip() const { return not_a_zip_; }

 private:
  std::string detail_;
  bool not_a_zip_;
};

struct ZipSummary {
  uint64_t entries = 0;
  uint64_t deflated_entries = 0;  // of them, deflated (LibTorch's code/ records)
  uint64_t data_bytes = 0;        // the entries' bytes as stored in the file, all CRC-checked
  uint64_t pickles = 0;           // of them, pickles walked by check_pickle (models/pickle_check.h)
};

// The file at `path` (label: the path). Throws ZipCheckError for a damaged archive, and a plain
// std::runtime_error naming the file when it cannot be opened or read.
ZipSummary check_zip_file(const std::string& path);
// An archive in memory (e.g. a model checkpoint's payload); `label` names it in errors.
ZipSummary check_zip_bytes(const void* data, size_t size, const std::string& label);

// The one way this tree opens a LibTorch archive from a file: check_zip_file, then LibTorch.
// ZipCheckError for a damaged file; what LibTorch throws (c10::Error, ...) for a valid zip it
// cannot read.
void load_checked_archive(torch::serialize::InputArchive& archive, const std::string& path);
torch::jit::Module load_checked_torchscript(const std::string& path);

}  // namespace qwm::models
