# libFuzzer targets of the sanitizer build (QWM_SANITIZE=ON; docs/reliability.md). Each reads
# untrusted files through one of our readers: an exception (std::exception) is the expected answer
# to bad input; a crash, a sanitizer report, an abort or std::terminate is a finding.
#
#   fuzz_run_config   qwm::load_run_config: the input as a YAML config file, and as key=value lines
#   fuzz_robomimic    qwm::load_robomimic_demos and envs::dataset::DatasetReader on the input as HDF5
#   fuzz_libero       envs::dataset::LiberoReader and qwm::load_libero_pixel_demos on it as HDF5
#   fuzz_checkpoint   the models/checkpoint.h loaders and qwm::load_run_checkpoint (byte 0 selects)
#   fuzz_results      the results store's records and the sweep plans (qwm/results/)
#
# Seeds: corpus/<target>/ (fuzz_run_config also starts from configs/ and has a dictionary).
# New inputs go to <build>/tests/fuzz/work/<target>/corpus, crashes to .../work/<target>/artifacts.
# Findings that still fail (in libtorch, libhdf5, qwm/run_folder.cpp): crashes/README.md.
# Each target is a ctest test with label fuzz that fuzzes for QWM_FUZZ_SECONDS.
set(QWM_FUZZ_SECONDS 60 CACHE STRING "Seconds each fuzz test (ctest label fuzz) runs")

function(qwm_add_fuzz_target name)
  cmake_parse_arguments(ARG "" "" "LIBS;SEEDS;OPTIONS;ENVIRONMENT" ${ARGN})
  add_executable(${name} ${name}.cpp)
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} qwm_warnings)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  # -fsanitize=fuzzer: libFuzzer's main() and coverage; the libraries have fuzzer-no-link.
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  qwm_sanitizer_runtime(${name} FUZZ)
  set(work ${CMAKE_CURRENT_BINARY_DIR}/work/${name})
  file(MAKE_DIRECTORY ${work}/corpus ${work}/artifacts)
  add_test(NAME fuzz.${name}
           COMMAND ${name} -max_total_time=${QWM_FUZZ_SECONDS} -rss_limit_mb=4096 -timeout=30
                   -print_final_stats=1 -artifact_prefix=${work}/artifacts/ ${ARG_OPTIONS}
                   ${work}/corpus ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name} ${ARG_SEEDS})
  math(EXPR limit "${QWM_FUZZ_SECONDS} + 300")
  set_tests_properties(fuzz.${name} PROPERTIES LABELS fuzz TIMEOUT ${limit}
                       ENVIRONMENT "OMP_NUM_THREADS=1;${ARG_ENVIRONMENT}")
endfunction()

qwm_add_fuzz_target(fuzz_run_config LIBS qwm_core SEEDS ${PROJECT_SOURCE_DIR}/configs
  OPTIONS -dict=${CMAKE_CURRENT_SOURCE_DIR}/fuzz_run_config.dict)
# Leaks are checked once at exit, not after each input: HDF5's caches set off libFuzzer's per-input
# check so often that it runs 6x slower. Seeds with variable-length strings: corpus_extra/ (libhdf5
# crashes on some of their corruptions, which the child-process string reads contain).
# allocator_may_return_null: a corrupt HDF5 header can make libhdf5 ask for terabytes; glibc's malloc
# returns NULL then and libhdf5 turns it into an error (one line from our reader), ASan would
# abort. A large request that can succeed is still a finding (libFuzzer's -malloc_limit_mb).
set(hdf5_env "ASAN_OPTIONS=allocator_may_return_null=1")
qwm_add_fuzz_target(fuzz_robomimic LIBS qwm_core OPTIONS -detect_leaks=0 ENVIRONMENT ${hdf5_env}
  SEEDS ${CMAKE_CURRENT_SOURCE_DIR}/corpus_extra/fuzz_robomimic)
qwm_add_fuzz_target(fuzz_libero LIBS qwm_core OPTIONS -detect_leaks=0 ENVIRONMENT ${hdf5_env})
# Every reader, the run checkpoints too: the zip check (models/zip_check.h) refuses a damaged
# archive before LibTorch's TorchScript importer, which crashes on some, reads it.
# QWM_FUZZ_REPAIR=1 by hand goes deeper (fuzz_checkpoint.cpp).
qwm_add_fuzz_target(fuzz_checkpoint LIBS qwm_core)
qwm_add_fuzz_target(fuzz_results LIBS qwm_core
  SEEDS ${PROJECT_SOURCE_DIR}/results ${PROJECT_SOURCE_DIR}/plans)
