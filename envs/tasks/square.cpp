// NutAssemblySquare: fit the square nut over the square peg (robosuite).
#include "envs/tasks/tasks.h"

#include "envs/robot.h"
#include "envs/tasks/task_common.h"

#include <fmt/format.h>

#include <cmath>

namespace qwm::envs::tasks {
namespace {

constexpr double kTableTop = 0.82;
constexpr double kSquarePeg[3] = {0.23, 0.1, 0.85};
constexpr double kRoundPeg[3] = {0.23, -0.1, 0.85};
constexpr double kNutHalfHeight = 0.01;

std::string square_xml() {
  std::string world = table_xml(kTableTop) + fmt::format(R"(
    <body name="peg1" pos="{sx} {sy} {sz}">
      <geom name="peg1_geom" type="box" size="0.016 0.016 0.1" rgba="0.85 0.7 0.1 1"/>
    </body>
    <body name="peg2" pos="{rx} {ry} {rz}">
      <geom name="peg2_geom" type="cylinder" size="0.02 0.1" rgba="0.3 0.3 0.8 1"/>
    </body>
    <body name="SquareNut" pos="-0.1125 0.1675 {nz}">
      <freejoint name="SquareNut_joint"/>
      <geom name="SquareNut_bar_px" type="box" pos="0.03325 0 0" size="0.0105 0.04375 0.01" density="100" rgba="0.6 0.4 0.2 1"/>
      <geom name="SquareNut_bar_nx" type="box" pos="-0.03325 0 0" size="0.0105 0.04375 0.01" density="100" rgba="0.6 0.4 0.2 1"/>
      <geom name="SquareNut_bar_py" type="box" pos="0 0.03325 0" size="0.03125 0.0105 0.01" density="100" rgba="0.6 0.4 0.2 1"/>
      <geom name="SquareNut_bar_ny" type="box" pos="0 -0.03325 0" size="0.03125 0.0105 0.01" density="100" rgba="0.6 0.4 0.2 1"/>
      <geom name="SquareNut_handle" type="box" pos="0.054 0 0" size="0.02525 0.015875 0.01" density="100" rgba="0.6 0.4 0.2 1"/>
      <site name="SquareNut_handle_site" pos="0.054 0 0" size="0.004" group="1" rgba="0 1 0 0.5"/>
    </body>
)", fmt::arg("sx", kSquarePeg[0]), fmt::arg("sy", kSquarePeg[1]), fmt::arg("sz", kSquarePeg[2]),
      fmt::arg("rx", kRoundPeg[0]), fmt::arg("ry", kRoundPeg[1]), fmt::arg("rz", kRoundPeg[2]),
      fmt::arg("nz", kTableTop + kNutHalfHeight));
  return scene_xml("qwm_square", {-0.56, 0.0, 0.912}, "", world);
}

class Square final : public TaskEnv {
 public:
  Square(const EnvOptions& options) : TaskEnv("square", square_xml(), 400, options) {
    nut_ = free_body("SquareNut");
  }

 protected:
  void place_objects(std::mt19937_64& rng, bool randomize) override {
    double x = randomize ? uniform(rng, -0.115, -0.11) : -0.1125;
    double y = randomize ? uniform(rng, 0.11, 0.225) : 0.1675;
    double yaw = randomize ? uniform(rng, 0.0, 2 * kPi) : 0.0;
    set_free_pose(nut_, {x, y, kTableTop + kNutHalfHeight}, yaw_quat(yaw));
  }

  // robosuite's on_peg (within 0.03 in x and y, below table + 0.05) and the gripper let go.
  bool check_success() const override {
    const double* p = data()->xpos + 3 * nut_.body;
    const bool on_peg = std::abs(p[0] - kSquarePeg[0]) < 0.03 && std::abs(p[1] - kSquarePeg[1]) < 0.03 &&
                        p[2] < kTableTop + 0.05;
    return on_peg && !fingers_touch(nut_.body);
  }

  int object_dim() const override { return 14; }
  void object_observation(double* out) const override { pose_features(nut_.body, out); }

 private:
  FreeBody nut_;
};

}  // namespace

std::unique_ptr<Env> make_square(const EnvOptions& options) { return std::make_unique<Square>(options); }

}  // namespace qwm::envs::tasks
