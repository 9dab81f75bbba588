// PickPlaceCan: move a can from the start bin into its cell of the goal bin (robosuite).
#include "envs/tasks/tasks.h"

#include "envs/robot.h"
#include "envs/tasks/task_common.h"

#include <fmt/format.h>

#include <cmath>

namespace qwm::envs::tasks {
namespace {

constexpr double kBinTop = 0.8;  // top of both bin floors
constexpr double kStartBin[2] = {0.1, -0.25};
constexpr double kGoalBin[2] = {0.1, 0.28};
constexpr double kCanRadius = 0.025, kCanHalfHeight = 0.04;
// robosuite's "not in hand" test: 1 - tanh(10 d) < 0.6  <=>  d > atanh(0.4) / 10.
const double kReleaseDistance = std::atanh(0.4) / 10;

std::string bin_xml(const std::string& name, const double centre[2]) {
  constexpr double hx = 0.2, hy = 0.25, floor_half = 0.02, wall_half_h = 0.025, wall_half_t = 0.01;
  return fmt::format(R"(    <body name="{n}" pos="{x} {y} {top}">
      <geom name="{n}_floor" type="box" pos="0 0 -{fh}" size="{hx} {hy} {fh}" rgba="0.55 0.4 0.25 1"/>
      <geom name="{n}_wall_front" type="box" pos="{wx} 0 {wz}" size="{wt} {hy} {wh}" rgba="0.45 0.3 0.2 1"/>
      <geom name="{n}_wall_back" type="box" pos="-{wx} 0 {wz}" size="{wt} {hy} {wh}" rgba="0.45 0.3 0.2 1"/>
      <geom name="{n}_wall_left" type="box" pos="0 {wy} {wz}" size="{hx} {wt} {wh}" rgba="0.45 0.3 0.2 1"/>
      <geom name="{n}_wall_right" type="box" pos="0 -{wy} {wz}" size="{hx} {wt} {wh}" rgba="0.45 0.3 0.2 1"/>
      <geom class="visual" type="box" pos="0 0 -{leg_z}" size="{hx} {hy} {leg_h}" rgba="0.5 0.5 0.5 1"/>
    </body>
)",
                     fmt::arg("n", name), fmt::arg("x", centre[0]), fmt::arg("y", centre[1]),
                     fmt::arg("top", kBinTop), fmt::arg("fh", floor_half), fmt::arg("hx", hx),
                     fmt::arg("hy", hy), fmt::arg("wx", hx - wall_half_t), fmt::arg("wy", hy - wall_half_t),
                     fmt::arg("wz", wall_half_h), fmt::arg("wt", wall_half_t), fmt::arg("wh", wall_half_h),
                     fmt::arg("leg_z", 2 * floor_half + (kBinTop - 2 * floor_half) / 2),
                     fmt::arg("leg_h", (kBinTop - 2 * floor_half) / 2 - 0.001));
}

std::string can_xml() {
  std::string world = bin_xml("bin1", kStartBin) + bin_xml("bin2", kGoalBin) + fmt::format(R"(
    <body name="Can" pos="{x} {y} {z}">
      <freejoint name="Can_joint"/>
      <geom name="Can_geom" type="cylinder" size="{r} {h}" density="100" friction="0.95 0.3 0.1" condim="4" rgba="0.75 0.75 0.8 1"/>
      <geom class="visual" type="cylinder" pos="0 0 0" size="{r2} {h2}" rgba="0.8 0.15 0.1 1"/>
    </body>
)", fmt::arg("x", kStartBin[0]), fmt::arg("y", kStartBin[1]), fmt::arg("z", kBinTop + kCanHalfHeight),
      fmt::arg("r", kCanRadius), fmt::arg("h", kCanHalfHeight), fmt::arg("r2", kCanRadius + 0.0005),
      fmt::arg("h2", kCanHalfHeight * 0.6));
  return scene_xml("qwm_can", {-0.56, 0.0, 0.912}, "", world);
}

class Can final : public TaskEnv {
 public:
  Can(const EnvOptions& options) : TaskEnv("can", can_xml(), 400, options) { can_ = free_body("Can"); }

 protected:
  void place_objects(std::mt19937_64& rng, bool randomize) override {
    const double range_x = 0.145 - kCanRadius, range_y = 0.195 - kCanRadius;
    double x = kStartBin[0] + (randomize ? uniform(rng, -range_x, range_x) : 0.0);
    double y = kStartBin[1] + (randomize ? uniform(rng, -range_y, range_y) : 0.0);
    double yaw = randomize ? uniform(rng, 0.0, 2 * kPi) : 0.0;
    set_free_pose(can_, {x, y, kBinTop + kCanHalfHeight}, yaw_quat(yaw));
  }

  // robosuite's not_in_bin for the can's cell (bin 3) plus "not in hand".
  bool check_success() const override {
    const double* p = data()->xpos + 3 * can_.body;
    const bool in_cell = p[0] > kGoalBin[0] && p[0] < kGoalBin[0] + 0.195 && p[1] > kGoalBin[1] &&
                         p[1] < kGoalBin[1] + 0.245 && p[2] > kBinTop && p[2] < kBinTop + 0.1;
    const double* g = grip_pos();
    const double distance = std::sqrt((p[0] - g[0]) * (p[0] - g[0]) + (p[1] - g[1]) * (p[1] - g[1]) +
                                      (p[2] - g[2]) * (p[2] - g[2]));
    return in_cell && distance > kReleaseDistance;
  }

  int object_dim() const override { return 14; }
  void object_observation(double* out) const override { pose_features(can_.body, out); }

 private:
  FreeBody can_;
};

}  // namespace

std::unique_ptr<Env> make_can(const EnvOptions& options) { return std::make_unique<Can>(options); }

}  // namespace qwm::envs::tasks
