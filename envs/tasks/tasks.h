#pragma once
// Factories of the concrete tasks (use make_env from envs/env.h instead).
#include "envs/task_env.h"

#include <memory>

namespace qwm::envs::tasks {

std::unique_ptr<Env> make_lift(const EnvOptions& options);
std::unique_ptr<Env> make_can(const EnvOptions& options);
std::unique_ptr<Env> make_square(const EnvOptions& options);
std::unique_ptr<Env> make_tool_hang(const EnvOptions& options);

}  // namespace qwm::envs::tasks
