# envs knows nothing of torch modules; VecEnv hands out batched observations as tensors.
qwm_add_library(qwm_envs TORCH DEPS mujoco::mujoco fmt::fmt nlohmann_json::nlohmann_json
  hdf5::hdf5_cpp hdf5::hdf5 ${QWM_OSMESA_LIBRARY} ${OpenCV_LIBS} Threads::Threads)
