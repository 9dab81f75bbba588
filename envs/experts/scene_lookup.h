#pragma once
// Reads object poses for the experts straight from the env's MuJoCo data by body name.
#include <string>
#include <vector>

#include "envs/env.h"
#include "envs/experts/pose_math.h"

namespace qwm::envs::experts {

// The id of the first body whose name is one of `names` (exact), else the first body whose name
// contains names[0]; throws std::runtime_error naming what was looked for.
int find_body(const Env& env, const std::vector<std::string>& names);
int find_geom(const Env& env, const std::vector<std::string>& names);
Pose body_pose(const Env& env, int body);
// The first geom attached to `body`; throws if it has none.
int first_geom(const Env& env, int body);
// Pose of a geom (world frame) and its size (MuJoCo geom_size: half sizes / radius).
Pose geom_pose(const Env& env, int geom);
Vec3 geom_size(const Env& env, int geom);

}  // namespace qwm::envs::experts
