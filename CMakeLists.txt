cmake_minimum_required(VERSION 3.18)
project(qwm VERSION 0.1.0 LANGUAGES C CXX)

option(QWM_BUILD_TESTS "Build the GoogleTest suites" ON)
option(QWM_BUILD_BENCH "Build the benchmark harness into the qwm program" ON)
option(QWM_BUILD_PYTHON "Build the Python module (docs/python.md) when pybind11 and python3-torch are there" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
  set(CMAKE_C_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

# QWM_SANITIZE=ON: ASan + UBSan everywhere and the libFuzzer targets (build-asan/, clang).
include(${PROJECT_SOURCE_DIR}/cmake/QwmSanitize.cmake)

# LibTorch: the distribution's CPU build by default; point CMAKE_PREFIX_PATH (or Torch_DIR)
# at a CUDA LibTorch to build the same code for a GPU.
find_package(Torch REQUIRED)
find_package(mujoco REQUIRED)
find_package(fmt REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio)
find_package(HDF5 REQUIRED COMPONENTS C CXX)
find_package(Threads REQUIRED)
find_library(QWM_OSMESA_LIBRARY OSMesa REQUIRED)  # software GL for headless rendering

# Warnings for our own code only (third-party headers come in as SYSTEM).
add_library(qwm_warnings INTERFACE)
target_compile_options(qwm_warnings INTERFACE -Wall -Wextra)

# Every target uses torch through one shared precompiled header (built once, ~40 s).
# Executables compile with -fPIC like the libraries so that they can reuse it.
# file(CONFIGURE) rewrites only on change, so reconfiguring does not rebuild the header's owner.
file(CONFIGURE OUTPUT ${CMAKE_BINARY_DIR}/qwm_pch.cpp
     CONTENT "// owner of the shared torch precompiled header\n")
add_library(qwm_pch STATIC ${CMAKE_BINARY_DIR}/qwm_pch.cpp)
target_link_libraries(qwm_pch PRIVATE ${TORCH_LIBRARIES})
target_precompile_headers(qwm_pch PRIVATE <torch/torch.h>)
function(qwm_use_torch_pch target)
  get_target_property(type ${target} TYPE)
  if(type STREQUAL "EXECUTABLE")
    set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE OFF)
    target_compile_options(${target} PRIVATE -fPIC)
  endif()
  target_precompile_headers(${target} REUSE_FROM qwm_pch)
endfunction()

include(GNUInstallDirs)
include(${PROJECT_SOURCE_DIR}/cmake/QwmLibrary.cmake)

add_subdirectory(models)
add_subdirectory(search)
add_subdirectory(envs)
add_subdirectory(qwm)
add_subdirectory(tools)
if(QWM_BUILD_PYTHON AND NOT QWM_SANITIZE)  # a sanitized module would need the sanitizer runtime preloaded into python3
  add_subdirectory(python)  # import qwm (docs/python.md)
endif()

if(QWM_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()

# Installation: headers, static libraries and a qwmConfig.cmake for find_package(qwm).
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
foreach(dir qwm models search envs)
  install(DIRECTORY ${dir}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/qwm/${dir}
          FILES_MATCHING PATTERN "*.h")
endforeach()
install(TARGETS qwm_models qwm_search qwm_envs qwm_core qwm_warnings
        EXPORT qwmTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
        INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/qwm)
install(TARGETS qwm RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(EXPORT qwmTargets NAMESPACE qwm:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/qwm)
configure_package_config_file(cmake/qwmConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/qwmConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/qwm)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/qwmConfigVersion.cmake
  COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/qwmConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/qwmConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/qwm)
