qwm_add_library(qwm_models TORCH DEPS fmt::fmt nlohmann_json::nlohmann_json)
# models/zip_check.cpp: CRC-32 and inflate of LibTorch archives before LibTorch parses them.
find_package(ZLIB REQUIRED)
target_link_libraries(qwm_models PRIVATE ZLIB::ZLIB)
