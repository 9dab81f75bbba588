find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable per folder (test_models, test_search, ...): every .cpp in tests/<folder>.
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
  gtest_discover_tests(test_${folder} DISCOVERY_TIMEOUT 120
    PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=1")
endfunction()

qwm_add_test_suite(models qwm_models)
qwm_add_test_suite(search qwm_search qwm_models)
qwm_add_test_suite(envs qwm_envs)
qwm_add_test_suite(qwm qwm_core)
qwm_add_test_suite(tools qwm_core)

# cmake --install, then find_package(qwm) from a downstream project (compiles one torch file).
add_test(NAME install.find_package
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install/check_install.sh ${PROJECT_BINARY_DIR}
                 ${PROJECT_SOURCE_DIR})
set_tests_properties(install.find_package PROPERTIES PASS_REGULAR_EXPRESSION "downstream ok"
                     TIMEOUT 600)

# The qwm program's error contract: one line on stderr, non-zero exit.
add_test(NAME tools.cli_errors COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tools/cli_errors.sh $<TARGET_FILE:qwm>)
# qwm info on a LIBERO-layout file that h5py wrote the way LIBERO does (text and --json).
set(QWM_TEST_PYTHON /usr/bin/python3 CACHE FILEPATH "python3 with h5py and numpy for the interop tests")
add_test(NAME envs.libero_info
         COMMAND ${QWM_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/envs/test_libero_info.py $<TARGET_FILE:qwm>)
# qwm collect -> qwm info round trip through the program, and its input errors.
add_test(NAME tools.collect_info
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tools/collect_info.sh $<TARGET_FILE:qwm>)
