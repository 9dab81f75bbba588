# envs knows nothing of torch modules; only VecEnv touches tensors (batched observations), so the
# torch precompiled header is not forced on every MuJoCo file.
qwm_add_library(qwm_envs TORCH NO_TORCH_PCH DEPS mujoco::mujoco fmt::fmt nlohmann_json::nlohmann_json
  hdf5::hdf5_cpp hdf5::hdf5 ${QWM_OSMESA_LIBRARY} ${OpenCV_LIBS} Threads::Threads)
# Eigen (header-only) for the controller's small fixed-size matrices.
find_package(Eigen3 REQUIRED NO_MODULE)
target_include_directories(qwm_envs SYSTEM PUBLIC ${EIGEN3_INCLUDE_DIR})
