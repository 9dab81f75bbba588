#include "models/atomic_file.h"

#include <fcntl.h>
#include <torch/serialize.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <stdexcept>

namespace qwm {

namespace {

// The temp files of writers that were killed (SIGKILL, a power cut) before they could remove them:
// <name>.tmp.<pid> beside the target, where no process <pid> runs any more.
void remove_stale_temp_files(const std::string& path) {
  namespace fs = std::filesystem;
  const fs::path target(path);
  const std::string prefix = target.filename().string() + ".tmp.";
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(target.parent_path().empty() ? "." : target.parent_path(), ec)) {
    const std::string name = entry.path().filename().string();
    if (name.compare(0, prefix.size(), prefix) != 0) continue;
    const std::string pid_text = name.substr(prefix.size());
    if (pid_text.empty() || pid_text.find_first_not_of("0123456789") != std::string::npos) continue;
    const long pid = std::strtol(pid_text.c_str(), nullptr, 10);
    if (pid > 0 && ::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH) fs::remove(entry.path(), ec);
  }
}

}  // namespace

AtomicFile::AtomicFile(std::string path) : path_(std::move(path)), temp_(path_ + ".tmp." + std::to_string(::getpid())) {
  remove_stale_temp_files(path_);
  fd_ = ::open(temp_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) throw std::runtime_error("cannot write '" + path_ + "': " + std::strerror(errno));
}

AtomicFile::~AtomicFile() {
  if (fd_ >= 0) {
    ::close(fd_);
    ::unlink(temp_.c_str());
  }
}

void AtomicFile::fail(const std::string& what) {
  const std::string reason = std::strerror(errno);
  ::close(fd_);
  fd_ = -1;
  ::unlink(temp_.c_str());
  throw std::runtime_error("failed to " + what + " '" + path_ + "': " + reason + "; the previous file is unchanged");
}

void AtomicFile::write(const void* data, size_t bytes) {
  if (fd_ < 0) throw std::logic_error("AtomicFile '" + path_ + "' written after it failed or was committed");
  const char* p = static_cast<const char*>(data);
  while (bytes > 0) {
    const ssize_t n = ::write(fd_, p, bytes);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      if (n == 0) errno = ENOSPC;
      fail("write");
    }
    p += n;
    bytes -= static_cast<size_t>(n);
  }
}

void AtomicFile::commit() {
  if (fd_ < 0) throw std::logic_error("AtomicFile '" + path_ + "' committed after it failed or was committed");
  if (::fsync(fd_) != 0) fail("flush");
  if (::close(fd_) != 0) {
    fd_ = -1;  // closed either way
    const std::string reason = std::strerror(errno);
    ::unlink(temp_.c_str());
    throw std::runtime_error("failed to close '" + path_ + "': " + reason + "; the previous file is unchanged");
  }
  fd_ = -1;
  if (::rename(temp_.c_str(), path_.c_str()) != 0) {
    const std::string reason = std::strerror(errno);
    ::unlink(temp_.c_str());
    throw std::runtime_error("cannot move '" + temp_ + "' over '" + path_ + "': " + reason);
  }
  // The rename itself reaches the disk with the folder's entry.
  const auto parent = std::filesystem::path(path_).parent_path();
  const int dir = ::open(parent.empty() ? "." : parent.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir >= 0) {
    ::fsync(dir);
    ::close(dir);
  }
}

void write_file_atomically(const std::string& path, const std::string& bytes) {
  AtomicFile file(path);
  file.write(bytes.data(), bytes.size());
  file.commit();
}

void save_archive_atomically(torch::serialize::OutputArchive& archive, const std::string& path) {
  AtomicFile file(path);
  // The writer is called from LibTorch's zip code, which must neither be unwound through nor be
  // told of a short write (it then throws from inside C code, which ends the process): a failure
  // is kept, the remaining bytes are skipped, and it is rethrown once the archive is done.
  std::exception_ptr failure;
  archive.save_to([&](const void* data, size_t bytes) -> size_t {
    if (!failure) {
      try {
        file.write(data, bytes);
      } catch (...) {
        failure = std::current_exception();
      }
    }
    return bytes;
  });
  if (failure) std::rethrow_exception(failure);
  file.commit();
}

}  // namespace qwm
