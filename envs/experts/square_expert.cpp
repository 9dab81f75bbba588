// Square (NutAssemblySquare): pick the square nut by its handle, carry it over the square peg with
// its hole square to the peg, lower it down the peg, let go and back away.
// Phases: approach -> descend -> grasp -> lift -> carry -> align -> insert -> release -> retreat.
#include <cmath>

#include "envs/experts/scene_lookup.h"
#include "envs/experts/task_experts.h"
#include "envs/experts/waypoint_expert.h"

namespace qwm::envs::experts {
namespace {

// The handle's free part (beyond the ring's outer edge at 0.04375 m) in the nut frame: the
// fingers (1 cm half width) close there without touching the ring.
constexpr double kHandleGraspX = 0.063;

class SquareExpert final : public WaypointExpert {
 public:
  SquareExpert(const Skill& skill, uint64_t seed) : WaypointExpert(skill, seed) {}

 private:
  void begin(const Observation&, Env& env, const Gripper&) override {
    nut_ = find_body(env, {"SquareNut"});
    peg_ = find_body(env, {"peg1"});
    rest_z_ = body_pose(env, nut_).pos[2];
    const int peg_geom = first_geom(env, peg_);
    const Pose peg_geom_pose = geom_pose(env, peg_geom);
    peg_top_ = peg_geom_pose.pos[2] + geom_size(env, peg_geom)[2];
  }

  // The grip-site pose that puts the nut at `nut_target`, given how the nut sits in the hand now.
  static Pose site_for_nut(const Pose& nut_target, const Pose& nut, const Gripper& gripper) {
    return compose(nut_target, relative(nut, gripper.site));
  }

  Waypoint plan(const Observation&, Env& env, const Gripper& gripper) override {
    const Pose nut = body_pose(env, nut_);
    const Pose peg = body_pose(env, peg_);
    switch (current_phase()) {
      case Phase::approach:
      case Phase::descend:
      case Phase::grasp:
      case Phase::lift:
      case Phase::retry: {
        const Vec3 nut_x = column(nut.rot, 0), nut_y = column(nut.rot, 1);
        PickPlan pick_plan;
        pick_plan.grasp.pos = add(nut.pos, scale(nut_x, kHandleGraspX));
        pick_plan.grasp.pos[2] = nut.pos[2] + 0.003;
        // Close across the handle (along the nut's y axis).
        pick_plan.grasp.rot = top_down(nearest_finger_heading(gripper, heading(nut_y), M_PI));
        pick_plan.object_z = nut.pos[2];
        pick_plan.lift_height = peg_top_ + 0.05 - nut.pos[2];
        if (auto waypoint = pick(pick_plan, gripper)) return *waypoint;
        enter(Phase::carry);
        [[fallthrough]];
      }
      case Phase::carry:
      case Phase::align: {
        if (!still_held(nut.pos[2], gripper)) return retry_from(gripper);
        const bool aligning = current_phase() == Phase::align;
        const double nut_yaw = heading(column(nut.rot, 0));
        const double peg_yaw = heading(column(peg.rot, 0));
        const double target_yaw = closest_equivalent(peg_yaw, M_PI / 2, nut_yaw);
        Pose nut_target;
        nut_target.rot = mul(rot_z(wrap_angle(target_yaw - nut_yaw)), nut.rot);
        nut_target.pos = {peg.pos[0], peg.pos[1], peg_top_ + (aligning ? 0.025 : 0.05)};
        // Climb before travelling so the nut never sweeps into the peg.
        if (!aligning && nut.pos[2] < peg_top_ + 0.03) nut_target.pos = {nut.pos[0], nut.pos[1], peg_top_ + 0.05};
        Waypoint w;
        w.gripper = 1;
        w.target = site_for_nut(nut_target, nut, gripper);
        w.speed_cap = aligning ? 0.4 : 1.0;
        w.allow_noise = !aligning;
        const double xy_error = std::hypot(nut.pos[0] - peg.pos[0], nut.pos[1] - peg.pos[1]);
        const double yaw_error = std::abs(wrap_angle(target_yaw - nut_yaw));
        if (!aligning && xy_error < 0.01 && nut.pos[2] > peg_top_ + 0.03) enter(Phase::align);
        if (aligning && xy_error < 0.003 && yaw_error < 0.05 && phase_steps() >= 3) enter(Phase::insert);
        if (aligning && phase_steps() > 120) enter(Phase::insert);
        return w;
      }
      case Phase::insert: {
        // Slide down the peg, keeping the hole centred on it.
        Pose nut_target = nut;
        nut_target.pos = {peg.pos[0], peg.pos[1], rest_z_ + 0.01};
        const double nut_yaw = heading(column(nut.rot, 0));
        const double target_yaw = closest_equivalent(heading(column(peg.rot, 0)), M_PI / 2, nut_yaw);
        nut_target.rot = mul(rot_z(wrap_angle(target_yaw - nut_yaw)), nut.rot);
        Waypoint w;
        w.gripper = 1;
        w.target = site_for_nut(nut_target, nut, gripper);
        w.speed_cap = 0.5;
        w.allow_pause = false;
        w.allow_noise = false;
        if (nut.pos[2] < rest_z_ + 0.02 || phase_steps() > 100) enter(Phase::release);
        // Jammed on the peg's top edge: back up and align again.
        if (phase_steps() > 30 && nut.pos[2] > peg_top_ - 0.02 && std::hypot(nut.pos[0] - peg.pos[0], nut.pos[1] - peg.pos[1]) > 0.004)
          enter(Phase::align);
        return w;
      }
      case Phase::release: {
        Waypoint w;
        w.gripper = -1;
        w.target = gripper.site;
        w.allow_pause = false;
        w.allow_noise = false;
        if (phase_steps() >= settle_steps(8)) enter(Phase::retreat);
        return w;
      }
      default: {  // retreat straight up until the env reports success
        Waypoint w;
        w.gripper = -1;
        w.target = gripper.site;
        w.target.pos[2] = peg_top_ + 0.05;
        return w;
      }
    }
  }

  int nut_ = -1, peg_ = -1;
  double rest_z_ = 0, peg_top_ = 0;
};

}  // namespace

std::unique_ptr<Expert> make_square_expert(const Skill& skill, uint64_t seed) {
  return std::make_unique<SquareExpert>(skill, seed);
}

}  // namespace qwm::envs::experts
