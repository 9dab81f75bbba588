qwm_add_library(qwm_core TORCH DEPS qwm_search qwm_models qwm_envs fmt::fmt yaml-cpp ${OpenCV_LIBS}
  nlohmann_json::nlohmann_json glog)  # glog: qwm/distributed.cpp quiets c10d's log while it meets the others
