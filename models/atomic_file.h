#pragma once
// Files that are either wholly written or not changed at all (docs/reliability.md): the bytes go
// to a temp file beside the target, are flushed to disk (fsync), then renamed over the target. A
// failed write (a full disk, a file-size limit, an unwritable folder) throws one std::runtime_error
// naming the file and the system's reason, removes the temp file and leaves the target as it was.
// A writer killed mid-write (SIGKILL) leaves its temp file, <name>.tmp.<pid>; the next write of the
// same target removes it. Every checkpoint, model file and run-folder rewrite goes through here.
#include <cstddef>
#include <string>

namespace torch::serialize {
class OutputArchive;
}

namespace qwm {

class AtomicFile {
 public:
  explicit AtomicFile(std::string path);  // creates <path>.tmp.<pid>; throws if it cannot
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  ~AtomicFile();                          // not committed: the temp file is removed

  void write(const void* data, size_t bytes);  // throws on a short or failed write
  void commit();                               // fsync, close, rename over the target

 private:
  [[noreturn]] void fail(const std::string& what);
  std::string path_, temp_;
  int fd_ = -1;
};

void write_file_atomically(const std::string& path, const std::string& bytes);
// torch::serialize::OutputArchive::save_to, streamed through an AtomicFile.
void save_archive_atomically(torch::serialize::OutputArchive& archive, const std::string& path);

}  // namespace qwm
