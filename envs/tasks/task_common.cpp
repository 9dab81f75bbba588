#include "envs/tasks/task_common.h"

#include <fmt/format.h>

namespace qwm::envs::tasks {

// The table top collides as a plane, drawn as a box: MuJoCo 2.2's box-box collider returns phantom
// deep contacts for some yaws of a box resting face-down on a box (the cube of Lift at seed 18
// was launched 13 cm in one step); plane-box contacts are exact. Objects cannot fall off its edge.
std::string table_xml(double top_z, double half_x, double half_y, double half_thickness, const std::string& rgba) {
  double leg_half = (top_z - 2 * half_thickness) / 2;
  std::string legs;
  for (int sx : {-1, 1}) {
    for (int sy : {-1, 1}) {
      legs += fmt::format(
          R"(      <geom class="visual" type="cylinder" pos="{} {} {}" size="0.025 {}" rgba="0.5 0.5 0.5 1"/>
)",
          sx * (half_x - 0.1), sy * (half_y - 0.1), -2 * half_thickness - leg_half, leg_half);
    }
  }
  return fmt::format(R"(    <body name="table" pos="0 0 {top}">
      <geom class="visual" type="box" pos="0 0 -{h}" size="{x} {y} {h}" rgba="{rgba}"/>
      <geom name="table_collision" type="plane" size="{x} {y} 0.01" friction="1 0.005 0.0001" rgba="0 0 0 0"/>
{legs}    </body>
)",
                     fmt::arg("top", top_z), fmt::arg("h", half_thickness), fmt::arg("x", half_x),
                     fmt::arg("y", half_y), fmt::arg("legs", legs), fmt::arg("rgba", rgba));
}

}  // namespace qwm::envs::tasks
