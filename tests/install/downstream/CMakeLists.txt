# A downstream project that uses an installed QWM through find_package(qwm).
cmake_minimum_required(VERSION 3.18)
project(qwm_downstream LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(qwm REQUIRED)
add_executable(downstream main.cpp)
target_link_libraries(downstream PRIVATE qwm::qwm_core)
