# qwm_add_library(<target> [TORCH] [NO_TORCH_PCH] DEPS <libs...>)
# One static library per top-level folder, built from every .cpp in it. TORCH links LibTorch and
# force-includes the shared torch precompiled header in every file; NO_TORCH_PCH keeps the link but
# not the header, for folders where only a few files include torch.
function(qwm_add_library target)
  cmake_parse_arguments(ARG "TORCH;NO_TORCH_PCH" "" "DEPS" ${ARGN})
  file(GLOB_RECURSE sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
  add_library(${target} STATIC ${sources})
  add_library(qwm::${target} ALIAS ${target})
  target_include_directories(${target} PUBLIC
    $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/qwm>)
  target_link_libraries(${target} PUBLIC ${ARG_DEPS} PRIVATE $<BUILD_INTERFACE:qwm_warnings>)
  if(ARG_TORCH)
    target_link_libraries(${target} PUBLIC ${TORCH_LIBRARIES})
    if(NOT ARG_NO_TORCH_PCH)
      qwm_use_torch_pch(${target})
    endif()
  endif()
endfunction()
