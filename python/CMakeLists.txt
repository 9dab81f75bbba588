# The Python module `import qwm` (docs/python.md): pybind11 bindings over the project's own
# libraries, for the python3 whose torch is the LibTorch this project links (Debian's
# python3-torch 1.13 and libtorch-dev are one build). Built into <build>/python/qwm/; import it
# with PYTHONPATH=<build>/python. Skipped, with a message, when a piece is missing.
set(QWM_PYTHON /usr/bin/python3 CACHE FILEPATH "the python3 the module is built for (its torch must be this LibTorch)")
set(Python_EXECUTABLE ${QWM_PYTHON})
find_package(Python 3 COMPONENTS Interpreter Development.Module)
if(Python_FOUND)
  find_package(pybind11 2.6 CONFIG QUIET)
endif()
find_path(QWM_TORCH_EXTENSION_INCLUDE torch/extension.h HINTS ${TORCH_INCLUDE_DIRS})
find_library(QWM_TORCH_PYTHON_LIBRARY torch_python HINTS ${TORCH_INSTALL_PREFIX}/lib)
if(NOT Python_FOUND OR NOT pybind11_FOUND OR NOT QWM_TORCH_EXTENSION_INCLUDE OR NOT QWM_TORCH_PYTHON_LIBRARY)
  message(STATUS "python module qwm: not built (needs ${QWM_PYTHON} with its headers, pybind11 and torch's "
                 "extension headers and libtorch_python: tools/setup installs python3-dev, pybind11-dev and python3-torch)")
  set(QWM_PYTHON_MODULE OFF PARENT_SCOPE)
  return()
endif()
message(STATUS "python module qwm: built for ${Python_EXECUTABLE} (pybind11 ${pybind11_VERSION})")
set(QWM_PYTHON_MODULE ON PARENT_SCOPE)

set(package_dir ${CMAKE_BINARY_DIR}/python/qwm)
add_library(qwm_python MODULE module.cpp tensors.cpp env_binding.cpp run_binding.cpp dataset_binding.cpp
            search_binding.cpp)
target_link_libraries(qwm_python PRIVATE qwm_core pybind11::module ${QWM_TORCH_PYTHON_LIBRARY} qwm_warnings)
target_include_directories(qwm_python PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(qwm_python PRIVATE TORCH_EXTENSION_NAME=_qwm)
pybind11_extension(qwm_python)  # no "lib" prefix, the interpreter's suffix (.cpython-311-x86_64-linux-gnu.so)
set_target_properties(qwm_python PROPERTIES OUTPUT_NAME _qwm LIBRARY_OUTPUT_DIRECTORY ${package_dir}
                      CXX_VISIBILITY_PRESET hidden)
string(REGEX MATCH "^[0-9]+\\.[0-9]+" QWM_TORCH_VERSION "${Torch_VERSION}")  # 1.13: what __init__ checks torch against
configure_file(qwm/__init__.py.in ${package_dir}/__init__.py @ONLY)
