# QWM_SANITIZE=ON: the sanitizer build (`tools/test --sanitize`, into build-asan/ with clang).
#
# Every target is compiled with AddressSanitizer + UndefinedBehaviorSanitizer; undefined behaviour
# aborts (-fno-sanitize-recover), so a test that hits it fails. Everything is also compiled with
# -fsanitize=fuzzer-no-link (coverage counters only), so the libFuzzer targets of tests/fuzz/ get
# coverage from the libraries they call; the flags are the same in every translation unit, which
# keeps the shared torch precompiled header usable. LibTorch, MuJoCo, HDF5 and the other system
# libraries are not instrumented (their bugs show up only as crashes or in freed memory).
# Runtime options and suppressions: tests/sanitize/ (qwm_sanitizer_runtime below).
option(QWM_SANITIZE "Build with ASan + UBSan (clang) and the libFuzzer targets of tests/fuzz" OFF)

# qwm_sanitizer_runtime(<target> [FUZZ]): links the sanitizer runtime options
# (tests/sanitize/sanitizer_options.cpp) into an executable; FUZZ picks the fuzz targets' leak
# suppressions (tests/sanitize/lsan_fuzz.supp) instead of the suite's (lsan.supp). The choice is
# a source property, so one folder holds either fuzz targets or others. No-op without QWM_SANITIZE.
function(qwm_sanitizer_runtime target)
  if(QWM_SANITIZE)
    cmake_parse_arguments(ARG "FUZZ" "" "" ${ARGN})
    set(options ${PROJECT_SOURCE_DIR}/tests/sanitize/sanitizer_options.cpp)
    set(suppressions ${PROJECT_SOURCE_DIR}/tests/sanitize/lsan.supp)
    if(ARG_FUZZ)
      set(suppressions ${PROJECT_SOURCE_DIR}/tests/sanitize/lsan_fuzz.supp)
    endif()
    target_sources(${target} PRIVATE ${options})
    set_source_files_properties(${options} PROPERTIES SKIP_PRECOMPILE_HEADERS ON
      COMPILE_DEFINITIONS "QWM_LSAN_SUPPRESSIONS=\"${suppressions}\"")
  endif()
endfunction()

if(NOT QWM_SANITIZE)
  return()
endif()

if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang" OR NOT CMAKE_C_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "QWM_SANITIZE needs clang (libFuzzer): configure a fresh build folder with "
                      "CC=clang-14 CXX=clang++-14, as `tools/build --sanitize` does")
endif()

set(QWM_SANITIZER_FLAGS
  -fsanitize=address,undefined
  -fno-sanitize-recover=undefined
  -fno-omit-frame-pointer
  -gline-tables-only)  # file:line in the reports at a fraction of -g's cost
add_compile_options(${QWM_SANITIZER_FLAGS} -fsanitize=fuzzer-no-link)
add_link_options(-fsanitize=address,undefined)
