#pragma once
// Process-wide runtime settings: LibTorch's thread count (set once, on purpose), the device,
// and which BLAS library the process actually loaded (for benchmark reports).
#include <exception>
#include <string>

namespace qwm {

// $QWM_THREADS if set and valid, else 1 (one thread beat two on the paper-sized matrices on
// 2-core machines; see docs/performance.md).
int default_thread_count();

// Sets LibTorch's intra-op and inter-op thread counts. Call once at start-up.
void set_thread_count(int threads);
int thread_count();

// glibc hands freed multi-MB blocks back to the kernel, so every new activation or gradient tensor
// page-faults its memory in again (measured 2-5x slower critic updates, docs/performance.md).
// keep_freed_memory(true) raises the mmap and trim thresholds so freed blocks are reused; main()
// calls it at start-up unless `--default-malloc` is given. Returns whether glibc accepted it.
bool keep_freed_memory(bool keep);
bool keeps_freed_memory();

// Returns allocate(); a failed allocation inside it (LibTorch's "can't allocate memory", or
// std::bad_alloc) becomes one std::runtime_error naming `what_sets_the_size`, the config keys that
// asked for that much memory, and the size asked for. Other exceptions pass unchanged.
[[noreturn]] void rethrow_naming_out_of_memory(std::exception_ptr error, const char* what_sets_the_size);
template <class Allocate>
auto naming_out_of_memory(const char* what_sets_the_size, Allocate&& allocate) {
  try {
    return allocate();
  } catch (...) {
    rethrow_naming_out_of_memory(std::current_exception(), what_sets_the_size);
  }
}

// A stop asked of a long command from outside (SIGTERM or SIGINT, e.g. `qwm sweep` at its
// deadline): after stop_on_signals(), the first such signal only sets stop_requested(), which the
// state trainer reads at its next episode end to checkpoint and return (docs/training.md, "Stopping
// a run"); a second one ends the process as usual.
void stop_on_signals();
bool stop_requested();

// The resolved path of the BLAS shared library mapped into this process (e.g.
// ".../openblas-openmp/libblas.so.3"), or "unknown".
std::string loaded_blas_library();

}  // namespace qwm
