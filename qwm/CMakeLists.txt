qwm_add_library(qwm_core TORCH DEPS qwm_search qwm_models qwm_envs fmt::fmt yaml-cpp ${OpenCV_LIBS}
  nlohmann_json::nlohmann_json glog)  # glog: qwm/distributed.cpp quiets c10d's log while it meets the others
# NCCL for CUDA tensors in the process group (qwm/distributed.cpp) when LibTorch is a CUDA build
# (its config finds CUDA and sets CAFFE2_USE_CUDA). Untested here: this machine has no GPU.
option(QWM_WITH_NCCL "use c10d's ProcessGroupNCCL for CUDA tensors (CUDA LibTorch only)" ${CAFFE2_USE_CUDA})
if(QWM_WITH_NCCL)
  target_compile_definitions(qwm_core PRIVATE QWM_WITH_NCCL USE_C10D_NCCL)
endif()
