// ToolHang: insert the L-shaped frame into the stand's mount, then hang the ring-ended tool on
// the frame's hook (robosuite ToolHang, rebuilt from boxes).
#include "envs/tasks/tasks.h"

#include "envs/robot.h"
#include "envs/tasks/task_common.h"

#include <fmt/format.h>

#include <cmath>
#include <string>

namespace qwm::envs::tasks {
namespace {

constexpr double kTableTop = 0.8;
// Stand (fixed): base plate 12 x 14 cm and a 16 cm shaft: a 10 cm solid post under a 6 cm deep
// square mount cavity, 1.4 cm wide for the frame's 1.2 cm shaft (deep and snug enough that the
// inserted frame leans at most ~2 degrees).
constexpr double kStandPos[2] = {-0.15, 0.2};
constexpr double kBaseHalf[3] = {0.06, 0.07, 0.005};
constexpr double kPostHeight = 0.10;
constexpr double kMountDepth = 0.06, kMountInnerHalf = 0.007, kMountWallHalf = 0.004;
// Frame: an 18 cm shaft (local z, a 1.2 cm square box, tip at -z) and a 9.5 cm arm (local +x)
// at its top, a thin rod of radius 4 mm ending in a hook that rises 6 mm above it (local +z).
// Lying flat (local y up) all three rest on the table: the arm's axis sits 2 mm below the shaft's.
constexpr double kShaftRadius = 0.006, kShaftHalf = 0.09, kArmLength = 0.095;
constexpr double kArmRadius = 0.004, kHookRise = 0.006;
constexpr double kArmZ = kShaftHalf - kShaftRadius;      // arm axis height on the shaft (local z)
constexpr double kArmY = kArmRadius - kShaftRadius;      // arm axis offset (local y)
constexpr double kHookX = kArmLength - kArmRadius;       // hook axis (local x)
// Tool: a ring (outer r 1.75 cm, inner r 1.05 cm, 8 box pieces, axis = local z), a handle along
// local +x and a head at its end. The handle is 1.2 cm thick, its bottom flush with the ring's.
constexpr double kRingOuter = 0.0175, kRingInner = 0.0105, kRingHalfThick = 0.0035;
constexpr double kHandleHalf[3] = {0.05, 0.008, 0.006};
constexpr double kHandleZ = kHandleHalf[2] - kRingHalfThick;
// Reset placements (our own: no source table of them was available): the frame lies with its
// shaft along world x (top toward the robot) and its arm pointing -y; the tool lies with its
// handle pointing -y. Upright in the stand, the frame's arm points -y, toward the table's middle.
constexpr double kFramePos[2] = {0.05, -0.15};
constexpr double kToolPos[2] = {0.1, 0.1};

// Eight boxes on a regular octagon: inner faces at kRingInner from the centre, outer at kRingOuter.
std::string ring_geoms() {
  const double radial_half = (kRingOuter - kRingInner) / 2;
  const double middle = (kRingOuter + kRingInner) / 2;
  const double tangential_half = kRingOuter * std::tan(kPi / 8);
  std::string out;
  for (int i = 0; i < 8; ++i) {
    const double a = 2 * kPi * i / 8;
    out += fmt::format(
        R"(      <geom name="tool_ring{i}" type="box" pos="{x:.6f} {y:.6f} 0" euler="0 0 {a:.6f}" size="{r} {t:.6f} {h}" density="500" rgba="0.25 0.25 0.3 1"/>
)",
        fmt::arg("i", i), fmt::arg("x", middle * std::cos(a)), fmt::arg("y", middle * std::sin(a)),
        fmt::arg("a", a), fmt::arg("r", radial_half), fmt::arg("t", tangential_half), fmt::arg("h", kRingHalfThick));
  }
  return out;
}

std::string tool_hang_xml() {
  const double post_top = kTableTop + 2 * kBaseHalf[2] + kPostHeight;
  const double wall_centre = kMountInnerHalf + kMountWallHalf;
  const double wall_span = kMountInnerHalf + 2 * kMountWallHalf;
  std::string stand = fmt::format(R"(
    <body name="stand" pos="{sx} {sy} {top}">
      <geom name="stand_base" type="box" pos="0 0 {bz}" size="{bx} {by} {bh}" rgba="0.3 0.3 0.35 1"/>
      <geom name="stand_post" type="box" pos="0 0 {pz}" size="{pw} {pw} {ph}" rgba="0.3 0.3 0.35 1"/>
      <geom name="stand_mount_px" type="box" pos="{wc} 0 {mz}" size="{wh} {ws} {mh}" rgba="0.35 0.35 0.4 1"/>
      <geom name="stand_mount_nx" type="box" pos="-{wc} 0 {mz}" size="{wh} {ws} {mh}" rgba="0.35 0.35 0.4 1"/>
      <geom name="stand_mount_py" type="box" pos="0 {wc} {mz}" size="{ws} {wh} {mh}" rgba="0.35 0.35 0.4 1"/>
      <geom name="stand_mount_ny" type="box" pos="0 -{wc} {mz}" size="{ws} {wh} {mh}" rgba="0.35 0.35 0.4 1"/>
      <site name="stand_mount_site" pos="0 0 {floor}" size="0.004" group="1" rgba="0 1 0 0.5"/>
    </body>
)", fmt::arg("sx", kStandPos[0]), fmt::arg("sy", kStandPos[1]), fmt::arg("top", kTableTop),
      fmt::arg("bz", kBaseHalf[2]), fmt::arg("bx", kBaseHalf[0]), fmt::arg("by", kBaseHalf[1]),
      fmt::arg("bh", kBaseHalf[2]), fmt::arg("pz", 2 * kBaseHalf[2] + kPostHeight / 2),
      fmt::arg("pw", wall_span), fmt::arg("ph", kPostHeight / 2), fmt::arg("wc", wall_centre),
      fmt::arg("mz", post_top - kTableTop + kMountDepth / 2), fmt::arg("wh", kMountWallHalf),
      fmt::arg("ws", wall_span), fmt::arg("mh", kMountDepth / 2), fmt::arg("floor", post_top - kTableTop));
  std::string frame = fmt::format(R"(
    <body name="frame" pos="{fx} {fy} {fz}">
      <freejoint name="frame_joint"/>
      <geom name="frame_shaft" type="capsule" fromto="0 0 -{sc} 0 0 {sc}" size="{sr}" condim="4" friction="1 0.02 0.0001" density="500" rgba="0.7 0.5 0.3 1"/>
      <geom name="frame_arm" type="capsule" fromto="0 {ay} {az} {hx} {ay} {az}" size="{ar}" density="500" rgba="0.7 0.5 0.3 1"/>
      <geom name="frame_hook" type="capsule" fromto="{hx} {ay} {az} {hx} {ay} {ht}" size="{ar}" density="500" rgba="0.7 0.5 0.3 1"/>
      <site name="frame_tip" pos="0 0 -{sh}" size="0.004" group="1" rgba="0 1 0 0.5"/>
      <site name="frame_hook_start" pos="{sr} {ay} {az}" size="0.003" group="1" rgba="0 0 1 0.5"/>
      <site name="frame_hook_end" pos="{he} {ay} {az}" size="0.003" group="1" rgba="0 0 1 0.5"/>
    </body>
)", fmt::arg("fx", kFramePos[0]), fmt::arg("fy", kFramePos[1]), fmt::arg("fz", kTableTop + kShaftRadius),
      fmt::arg("sc", kShaftHalf - kShaftRadius), fmt::arg("sr", kShaftRadius), fmt::arg("sh", kShaftHalf),
      fmt::arg("ay", kArmY), fmt::arg("az", kArmZ), fmt::arg("hx", kHookX), fmt::arg("ar", kArmRadius),
      fmt::arg("ht", kArmZ + kHookRise), fmt::arg("he", kHookX - kArmRadius));
  std::string tool = fmt::format(R"(
    <body name="tool" pos="{x} {y} {z}">
      <freejoint name="tool_joint"/>
{ring}      <geom name="tool_handle" type="box" pos="{hx} 0 {hz}" size="{h0} {h1} {h2}" density="500" rgba="0.25 0.25 0.3 1"/>
      <geom name="tool_head" type="box" pos="{ex} 0 {hz}" size="0.01 0.014 {h2}" density="500" rgba="0.25 0.25 0.3 1"/>
    </body>
)", fmt::arg("x", kToolPos[0]), fmt::arg("y", kToolPos[1]), fmt::arg("z", kTableTop + kRingHalfThick),
      fmt::arg("ring", ring_geoms()), fmt::arg("hx", kRingOuter - 0.002 + kHandleHalf[0]), fmt::arg("hz", kHandleZ),
      fmt::arg("h0", kHandleHalf[0]), fmt::arg("h1", kHandleHalf[1]), fmt::arg("h2", kHandleHalf[2]),
      fmt::arg("ex", kRingOuter - 0.002 + 2 * kHandleHalf[0] + 0.008));
  return scene_xml("qwm_tool_hang", {-0.56, 0.0, 0.912}, "", table_xml(kTableTop) + stand + frame + tool);
}

double distance(const double* a, const double* b) {
  return std::sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
}

class ToolHang final : public TaskEnv {
 public:
  ToolHang(const EnvOptions& options) : TaskEnv("tool_hang", tool_hang_xml(), 700, options) {
    stand_ = require_id(model(), mjOBJ_BODY, "stand");
    frame_ = free_body("frame");
    tool_ = free_body("tool");
    mount_site_ = require_id(model(), mjOBJ_SITE, "stand_mount_site");
    tip_site_ = require_id(model(), mjOBJ_SITE, "frame_tip");
    hook_start_ = require_id(model(), mjOBJ_SITE, "frame_hook_start");
    hook_end_ = require_id(model(), mjOBJ_SITE, "frame_hook_end");
  }

  // Frame shaft within 10 degrees of vertical and its tip within 0.05 m of the mount floor.
  bool frame_is_assembled() const {
    const double* shaft_axis_z = data()->xmat + 9 * frame_.body + 6;  // third row: world z of local axes
    const double tilt_cos = shaft_axis_z[2];
    const double* tip = data()->site_xpos + 3 * tip_site_;
    const double* mount = data()->site_xpos + 3 * mount_site_;
    return tilt_cos > std::cos(10.0 * kPi / 180) && distance(tip, mount) < 0.05;
  }

  // Ring centre within the inner radius of the hook line, between the arm's root and hook, ring
  // axis along the line, and the fingers not touching the tool.
  bool tool_on_frame() const {
    const mjData* d = data();
    const double* a = d->site_xpos + 3 * hook_start_;
    const double* b = d->site_xpos + 3 * hook_end_;
    const double* c = d->xpos + 3 * tool_.body;
    double line[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    double length = std::sqrt(line[0] * line[0] + line[1] * line[1] + line[2] * line[2]);
    double along = ((c[0] - a[0]) * line[0] + (c[1] - a[1]) * line[1] + (c[2] - a[2]) * line[2]) / length;
    if (along < 0 || along > length) return false;
    double off[3];
    for (int k = 0; k < 3; ++k) off[k] = c[k] - a[k] - along * line[k] / length;
    if (std::sqrt(off[0] * off[0] + off[1] * off[1] + off[2] * off[2]) > kRingInner) return false;
    // The ring's axis is the tool's local z: the third column of its rotation matrix.
    const double* r = d->xmat + 9 * tool_.body;
    double axis_dot = std::abs(r[2] * line[0] + r[5] * line[1] + r[8] * line[2]) / length;
    return axis_dot > std::cos(45.0 * kPi / 180) && !fingers_touch(tool_.body);
  }

 protected:
  void place_objects(std::mt19937_64& rng, bool randomize) override {
    auto noise = [&](double half) { return randomize ? uniform(rng, -half, half) : 0.0; };
    // Frame lies flat: local x (arm) -> world -y, local y -> world z (up), local z (shaft) ->
    // world -x; then a yaw about its centre.
    const double flat_q[4] = {0.5, 0.5, -0.5, -0.5};
    const auto yaw_q = yaw_quat(noise(kPi / 18));
    double frame_q[4];
    mju_mulQuat(frame_q, yaw_q.data(), flat_q);
    set_free_pose(frame_, {kFramePos[0] + noise(0.02), kFramePos[1] + noise(0.02), kTableTop + kShaftRadius},
                  {frame_q[0], frame_q[1], frame_q[2], frame_q[3]});
    set_free_pose(tool_, {kToolPos[0] + noise(0.02), kToolPos[1] + noise(0.02), kTableTop + kRingHalfThick},
                  yaw_quat(-kPi / 2 + noise(kPi / 18)));
  }

  bool check_success() const override { return frame_is_assembled() && tool_on_frame(); }

  int object_dim() const override { return 44; }
  void object_observation(double* out) const override {
    pose_features(stand_, out);
    pose_features(frame_.body, out + 14);
    pose_features(tool_.body, out + 28);
    out[42] = frame_is_assembled() ? 1.0 : 0.0;
    out[43] = tool_on_frame() ? 1.0 : 0.0;
  }

 private:
  int stand_ = -1, mount_site_ = -1, tip_site_ = -1, hook_start_ = -1, hook_end_ = -1;
  FreeBody frame_, tool_;
};

}  // namespace

std::unique_ptr<Env> make_tool_hang(const EnvOptions& options) { return std::make_unique<ToolHang>(options); }

}  // namespace qwm::envs::tasks
