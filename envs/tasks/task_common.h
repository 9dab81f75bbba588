#pragma once
// Small pieces shared by the task definitions (internal to envs/tasks).
#include <array>
#include <cmath>
#include <random>
#include <string>

namespace qwm::envs::tasks {

inline constexpr double kPi = 3.14159265358979323846;

// A table whose top surface is at `top_z`, centred at the origin, with visual legs.
std::string table_xml(double top_z, double half_x = 0.4, double half_y = 0.4, double half_thickness = 0.025,
                      const std::string& rgba = "0.8 0.75 0.65 1");

inline std::array<double, 4> yaw_quat(double yaw) {  // w x y z
  return {std::cos(yaw / 2), 0.0, 0.0, std::sin(yaw / 2)};
}

inline double uniform(std::mt19937_64& rng, double low, double high) {
  return std::uniform_real_distribution<double>(low, high)(rng);
}

}  // namespace qwm::envs::tasks
