#pragma once
// Process-wide runtime settings: LibTorch's thread count (set once, on purpose), the device,
// and which BLAS library the process actually loaded (for benchmark reports).
#include <string>

namespace qwm {

// $QWM_THREADS if set and valid, else 1 (one thread beat two on the paper-sized matrices on
// 2-core machines; see docs/performance.md).
int default_thread_count();

// Sets LibTorch's intra-op and inter-op thread counts. Call once at start-up.
void set_thread_count(int threads);
int thread_count();

// The resolved path of the BLAS shared library mapped into this process (e.g.
// ".../openblas-openmp/libblas.so.3"), or "unknown".
std::string loaded_blas_library();

}  // namespace qwm
