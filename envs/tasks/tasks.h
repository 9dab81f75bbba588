#pragma once
// Factories of the concrete tasks, named by the task registry (envs/registry.cpp); use make_env.
#include "envs/task_env.h"

#include <memory>

namespace qwm::envs::tasks {

std::unique_ptr<Env> make_lift(const EnvOptions& options);
// Lift's dense reward in a state of its scene (kinematics and contacts computed): robosuite's staged
// reward, 1 once the cube is lifted, else (1 - tanh(10 d) + 0.25 grasp) / 2.25 (docs/envs.md).
double lift_dense_reward(const mjModel* model, const mjData* data);
std::unique_ptr<Env> make_can(const EnvOptions& options);
std::unique_ptr<Env> make_square(const EnvOptions& options);
std::unique_ptr<Env> make_tool_hang(const EnvOptions& options);
// The pixel tasks (LIBERO-90 task indices), envs/tasks/libero_scenes.cpp.
std::unique_ptr<Env> make_libero_2(const EnvOptions& options);
std::unique_ptr<Env> make_libero_28(const EnvOptions& options);
std::unique_ptr<Env> make_libero_29(const EnvOptions& options);
std::unique_ptr<Env> make_libero_60(const EnvOptions& options);
std::unique_ptr<Env> make_libero_79(const EnvOptions& options);
// The 1-D reach toy, no MuJoCo (envs/tasks/reach1d.h).
std::unique_ptr<Env> make_reach1d(const EnvOptions& options);

}  // namespace qwm::envs::tasks
