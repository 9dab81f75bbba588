qwm_add_library(qwm_models TORCH DEPS fmt::fmt nlohmann_json::nlohmann_json)
