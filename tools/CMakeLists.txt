# The qwm program: every .cpp under tools/ is compiled straight into it, so each subcommand
# file registers itself (tools/command_registry.h) without a central list to edit.
file(GLOB_RECURSE qwm_tool_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(qwm ${qwm_tool_sources})
target_link_libraries(qwm PRIVATE qwm_core CLI11::CLI11 qwm_warnings)
target_compile_definitions(qwm PRIVATE QWM_VERSION="${PROJECT_VERSION}"
  $<$<BOOL:${QWM_BUILD_BENCH}>:QWM_BUILD_BENCH=1>)
qwm_use_torch_pch(qwm)
qwm_sanitizer_runtime(qwm)
