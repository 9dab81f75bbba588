// Can (PickPlaceCan): pick the can from the start bin, carry it over the wall into its cell of the
// goal bin, lower it, let go and back away (success needs the gripper clear of the can).
// Phases: approach -> descend -> grasp -> lift -> carry -> insert (lower) -> release -> retreat.
#include <algorithm>
#include <cmath>

#include "envs/experts/scene_lookup.h"
#include "envs/experts/task_experts.h"
#include "envs/experts/waypoint_expert.h"

namespace qwm::envs::experts {
namespace {

// The can's goal cell in the goal bin (docs/envs.md) is x in (0.1, 0.295), y in (0.28, 0.525); aim
// 6-7 cm inside its near corner, the side the arm reaches comfortably.
constexpr double kGoalX = 0.16, kGoalY = 0.35;

class CanExpert final : public WaypointExpert {
 public:
  CanExpert(const Skill& skill, uint64_t seed) : WaypointExpert(skill, seed) {}

 private:
  void begin(const Observation&, Env& env, const Gripper& gripper) override {
    can_ = find_body(env, {"Can"});
    const Pose can = body_pose(env, can_);
    rest_z_ = can.pos[2];
    base_ = body_pose(env, find_body(env, {"robot0_link0"})).pos;
    goal_ = {kGoalX, kGoalY, rest_z_};
    (void)gripper;
  }

  // A cylinder grasps at any heading: close the fingers across the line from the robot base, and
  // lean the wrist out for far targets (the bins' far corners are at the edge of the arm's reach).
  Mat3 reach_rotation(const Vec3& target, const Gripper& gripper) const {
    const Vec3 radial{target[0] - base_[0], target[1] - base_[1], 0};
    const double tilt = std::clamp((norm(radial) - 0.65) * 2.5, 0.0, 0.5);
    return tilted_down(nearest_finger_heading(gripper, heading(radial) + M_PI / 2, M_PI), tilt, radial);
  }

  Waypoint plan(const Observation&, Env& env, const Gripper& gripper) override {
    const Pose can = body_pose(env, can_);
    const double carry_z = rest_z_ + 0.10;  // can bottom 4 cm above the bin walls
    switch (current_phase()) {
      case Phase::approach:
      case Phase::descend:
      case Phase::grasp:
      case Phase::lift:
      case Phase::retry: {
        PickPlan pick_plan;
        pick_plan.grasp.pos = add(can.pos, {0, 0, 0.01});  // a little above centre: the hand clears the top
        pick_plan.grasp.rot = reach_rotation(can.pos, gripper);
        pick_plan.object_z = can.pos[2];
        pick_plan.lift_height = carry_z - (can.pos[2] + 0.01);
        if (auto waypoint = pick(pick_plan, gripper)) return *waypoint;
        enter(Phase::carry);
        [[fallthrough]];
      }
      case Phase::carry: {
        if (!still_held(can.pos[2], gripper)) return retry_from(gripper);
        Waypoint w;
        w.gripper = 1;
        w.target.rot = reach_rotation(goal_, gripper);
        // Put the can (not the grip site) over the goal: carry the grasp offset along.
        const Vec3 offset = sub(gripper.site.pos, can.pos);
        w.target.pos = {goal_[0] + offset[0], goal_[1] + offset[1], carry_z};
        // First rise to the carry height, then travel.
        if (gripper.site.pos[2] < carry_z - 0.03) w.target.pos = {gripper.site.pos[0], gripper.site.pos[1], carry_z};
        w.pos_tolerance = 0.015;
        if ((reached(w, gripper) && gripper.site.pos[2] > carry_z - 0.03) || phase_steps() > 250) enter(Phase::insert);
        return w;
      }
      case Phase::insert: {
        Waypoint w;
        w.gripper = 1;
        w.target.rot = reach_rotation(goal_, gripper);
        const Vec3 offset = sub(gripper.site.pos, can.pos);
        w.target.pos = {goal_[0] + offset[0], goal_[1] + offset[1], goal_[2] + 0.012 + offset[2]};
        w.pos_tolerance = 0.01;
        w.speed_cap = 0.7;
        if (reached(w, gripper) || phase_steps() > 80) enter(Phase::release);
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
      default: {  // retreat: straight up until the env reports success
        Waypoint w;
        w.gripper = -1;
        w.target.rot = gripper.site.rot;
        w.target.pos = add(gripper.site.pos, scale(gripper.approach_axis, -0.1));  // back out along the fingers
        return w;
      }
    }
  }

  int can_ = -1;
  double rest_z_ = 0;
  Vec3 goal_{}, base_{};
};

}  // namespace

std::unique_ptr<Expert> make_can_expert(const Skill& skill, uint64_t seed) {
  return std::make_unique<CanExpert>(skill, seed);
}

}  // namespace qwm::envs::experts
