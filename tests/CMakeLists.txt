find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable per folder (test_models, test_search, ...): every .cpp in tests/<folder>. Its
# tests carry the label suite_<folder> (CI's sanitized subset: tools/test --sanitize-subset).
function(qwm_add_test_suite folder)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*.cpp)
  if(NOT sources)
    return()
  endif()
  add_executable(test_${folder} ${sources})
  target_link_libraries(test_${folder} PRIVATE ${ARGN} GTest::gtest GTest::gmock GTest::gtest_main
    qwm_warnings)
  target_include_directories(test_${folder} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_definitions(test_${folder} PRIVATE
    QWM_SOURCE_DIR="${PROJECT_SOURCE_DIR}" QWM_BINARY_DIR="${PROJECT_BINARY_DIR}")
  qwm_use_torch_pch(test_${folder})
  qwm_sanitizer_runtime(test_${folder})
  gtest_discover_tests(test_${folder} DISCOVERY_TIMEOUT 120
    PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=1" LABELS suite_${folder})
endfunction()

qwm_add_test_suite(models qwm_models)
qwm_add_test_suite(search qwm_search qwm_models)
qwm_add_test_suite(envs qwm_envs)
qwm_add_test_suite(qwm qwm_core)
qwm_add_test_suite(tools qwm_core)

# cmake --install, then find_package(qwm) from a downstream project (compiles one torch file).
# Not in the sanitizer build: its instrumented libraries need the sanitizer runtime, which the
# downstream project (plain g++) does not link.
if(NOT QWM_SANITIZE)
  add_test(NAME install.find_package
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install/check_install.sh ${PROJECT_BINARY_DIR}
                   ${PROJECT_SOURCE_DIR})
  set_tests_properties(install.find_package PROPERTIES PASS_REGULAR_EXPRESSION "downstream ok"
                       TIMEOUT 600)
endif()

# The qwm program's error contract: one line on stderr, non-zero exit.
add_test(NAME tools.cli_errors COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tools/cli_errors.sh $<TARGET_FILE:qwm>)
# qwm info on a LIBERO-layout file that h5py wrote the way LIBERO does (text and --json).
set(QWM_TEST_PYTHON /usr/bin/python3 CACHE FILEPATH "python3 with h5py and numpy for the interop tests")
add_test(NAME envs.libero_info
         COMMAND ${QWM_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/envs/test_libero_info.py $<TARGET_FILE:qwm>)
# tools/lift_goal_table.py's sums (resumed segments, the budget, partial runs) on hand-made metrics.
add_test(NAME tools.lift_goal_table COMMAND ${QWM_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/tools/test_lift_goal_table.py)
set_tests_properties(tools.lift_goal_table PROPERTIES PASS_REGULAR_EXPRESSION "lift_goal_table ok")
# qwm collect -> qwm info round trip through the program, and its input errors.
add_test(NAME tools.collect_info
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tools/collect_info.sh $<TARGET_FILE:qwm>)
# Every qwm command in README, docs/ and the configs' and plans' comments still parses (its
# subcommand, flags and config keys), and the checker catches the four stale ones of its fixture.
add_test(NAME tools.doc_commands
         COMMAND ${QWM_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/tools/doc_commands.py $<TARGET_FILE:qwm> ${PROJECT_SOURCE_DIR})
add_test(NAME tools.doc_commands_catches
         COMMAND ${QWM_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/tools/doc_commands.py $<TARGET_FILE:qwm>
                 ${CMAKE_CURRENT_SOURCE_DIR}/tools/doc_commands_fixture --expect-stale 4)
set_tests_properties(tools.doc_commands PROPERTIES TIMEOUT 600)
# Bad inputs through the qwm program (configs, arguments, demos, checkpoints, world models):
# short "qwm: error:" messages naming the input, no trace, nothing half-written.
add_test(NAME tools.bad_input COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tools/bad_input.sh $<TARGET_FILE:qwm>)
set_tests_properties(tools.bad_input PROPERTIES LABELS bad_input TIMEOUT 600
                     ENVIRONMENT "QWM_TEST_PYTHON=${QWM_TEST_PYTHON}")
# qwm sweep / qwm report on the 1-D reach toy: records, skips, deadlines, resumes (docs/results.md).
add_test(NAME tools.sweep COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tools/sweep.sh $<TARGET_FILE:qwm>)
set_tests_properties(tools.sweep PROPERTIES PASS_REGULAR_EXPRESSION "sweep ok" TIMEOUT 600)
# Crash safety (docs/reliability.md): train, train-wm and train-vwm killed with SIGKILL and resumed
# equal uninterrupted runs; full disks, file-size limits and read-only folders give one-line errors.
add_test(NAME tools.crash_safety COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tools/crash_safety.sh $<TARGET_FILE:qwm> 3)
add_test(NAME tools.full_disk COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tools/full_disk.sh $<TARGET_FILE:qwm>)
set_tests_properties(tools.crash_safety tools.full_disk PROPERTIES LABELS reliability TIMEOUT 600)
# Data-parallel train-wm on 2 ranks over loopback (docs/distributed.md): equal to 1 process on the
# doubled batch, resumable, and a dead rank, an absent master or a wrong world size end in one line.
add_test(NAME tools.distributed COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tools/distributed.sh $<TARGET_FILE:qwm>)
set_tests_properties(tools.distributed PROPERTIES LABELS distributed TIMEOUT 300)

# The Python module (docs/python.md) through Debian's python3: a rollout and an evaluation equal the
# qwm program's, act() with the search on and off, every bad input a Python exception of one line.
if(QWM_PYTHON_MODULE)
  add_test(NAME python.module COMMAND ${QWM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/python/test_qwm.py $<TARGET_FILE:qwm>)
  set_tests_properties(python.module PROPERTIES PASS_REGULAR_EXPRESSION "python module ok" TIMEOUT 300
                       ENVIRONMENT "PYTHONPATH=${PROJECT_BINARY_DIR}/python;OMP_NUM_THREADS=1")
endif()

# The sanitizer build's libFuzzer targets (label fuzz). tools.bad_input caps memory there with
# ASan's allocation limit instead of `ulimit -v`, which cannot hold ASan's shadow memory.
if(QWM_SANITIZE)
  set_property(TEST tools.bad_input APPEND PROPERTY ENVIRONMENT "QWM_SANITIZED=1")
  add_subdirectory(fuzz)
endif()
