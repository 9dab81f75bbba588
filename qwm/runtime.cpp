#include "qwm/runtime.h"

#include <fmt/format.h>
#include <torch/torch.h>

#include <malloc.h>
#include <signal.h>

#include <atomic>
#include <csignal>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <new>
#include <regex>
#include <string>

namespace qwm {

int default_thread_count() {
  if (const char* env = std::getenv("QWM_THREADS")) {
    char* end = nullptr;
    const long value = std::strtol(env, &end, 10);
    if (end != env && *end == '\0' && value >= 1 && value <= 256) return static_cast<int>(value);
  }
  return 1;
}

void set_thread_count(int threads) {
  torch::set_num_threads(threads);
  static bool interop_set = false;  // LibTorch allows setting inter-op threads only once
  if (!interop_set) {
    torch::set_num_interop_threads(1);
    interop_set = true;
  }
}

int thread_count() { return torch::get_num_threads(); }

namespace {
bool keeping_freed_memory = false;
}

bool keep_freed_memory(bool keep) {
  if (!keep) return true;
  // glibc caps M_MMAP_THRESHOLD at 32 MiB, and batched searches allocate larger tensors, so serve
  // every block from the heap (M_MMAP_MAX = 0) and never trim it (a training process keeps its
  // working set anyway).
  const bool accepted =
      mallopt(M_MMAP_MAX, 0) == 1 && mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1;
  keeping_freed_memory = accepted;
  return accepted;
}

bool keeps_freed_memory() { return keeping_freed_memory; }

std::string loaded_blas_library() {
  // Make sure BLAS is loaded (LibTorch may load it lazily), then read our own memory map.
  (void)torch::mm(torch::ones({2, 2}), torch::ones({2, 2}));
  std::ifstream maps("/proc/self/maps");
  std::string line;
  while (std::getline(maps, line)) {
    const auto slash = line.find('/');
    if (slash == std::string::npos) continue;
    const std::string path = line.substr(slash);
    const std::string name = std::filesystem::path(path).filename().string();
    if (name.find("blas") != std::string::npos || name.find("mkl_core") != std::string::npos) {
      std::error_code ec;
      const auto resolved = std::filesystem::canonical(path, ec);
      return ec ? path : resolved.string();
    }
  }
  return "unknown";
}

void rethrow_naming_out_of_memory(std::exception_ptr error, const char* what_sets_the_size) {
  auto fail = [&](const std::string& asked) {
    throw std::runtime_error(fmt::format("not enough memory{}: lower {}", asked, what_sets_the_size));
  };
  try {
    std::rethrow_exception(error);
  } catch (const std::bad_alloc&) {
    fail("");
  } catch (const c10::Error& e) {
    const std::string message = e.what_without_backtrace();
    if (message.find("can't allocate memory") == std::string::npos) throw;
    std::smatch bytes;
    if (std::regex_search(message, bytes, std::regex("allocate (\\d+) bytes")))
      fail(fmt::format(" ({:.1f} GB asked for)", std::stod(bytes[1].str()) / 1e9));
    fail("");
  }
  std::abort();  // not reached: every branch throws
}

namespace {
std::atomic<bool> stop_signalled{false};
extern "C" void note_stop_signal(int signal_number) {
  stop_signalled.store(true);
  std::signal(signal_number, SIG_DFL);  // a second signal ends the process
}
}  // namespace

void stop_on_signals() {
  std::signal(SIGTERM, note_stop_signal);
  std::signal(SIGINT, note_stop_signal);
}
bool stop_requested() { return stop_signalled.load(); }

}  // namespace qwm
