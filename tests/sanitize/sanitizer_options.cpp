// Default runtime options of the sanitizer build (QWM_SANITIZE=ON, cmake/QwmSanitize.cmake),
// linked into every executable of that build: the tests, the qwm program and the fuzz targets.
// They apply however the program is started (ctest, gtest discovery at build time, by hand);
// ASAN_OPTIONS / UBSAN_OPTIONS / LSAN_OPTIONS in the environment are read after them and win.
// The suppression files beside this one say why each entry is there.
#ifndef QWM_LSAN_SUPPRESSIONS
#error "QWM_LSAN_SUPPRESSIONS must name a suppressions file (cmake/QwmSanitize.cmake sets it)"
#endif

extern "C" {

// Names the sanitizer runtimes look up (weak hooks): the default value of their *_OPTIONS.
const char* __asan_default_options() { return "check_initialization_order=1:strict_init_order=1"; }

const char* __ubsan_default_options() { return "print_stacktrace=1:report_error_type=1"; }

// print_suppressions=0: no table of the suppressions used at exit, so that a program's stderr is
// what it wrote (tests/tools/ check one-line errors).
const char* __lsan_default_options() {
  return "suppressions=" QWM_LSAN_SUPPRESSIONS ":print_suppressions=0";
}

}  // extern "C"
