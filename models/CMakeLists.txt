qwm_add_library(qwm_models TORCH DEPS fmt::fmt nlohmann_json::nlohmann_json)
# models/zip_check.cpp: CRC-32 and inflate of LibTorch archives before LibTorch parses them.
find_package(ZLIB REQUIRED)
target_link_libraries(qwm_models PRIVATE ZLIB::ZLIB)
# CriticTrainer's fused Adam (bfloat16 mode): a vectorised square root needs errno off; the values
# are the same (docs/performance.md, "bfloat16 critic update").
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" OR CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  set_source_files_properties(critic_trainer.cpp PROPERTIES COMPILE_OPTIONS "-fno-math-errno" SKIP_PRECOMPILE_HEADERS ON)
endif()
