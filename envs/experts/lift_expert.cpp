// Lift: grasp the cube from above with the fingers square to its faces and raise it.
// Phases: approach -> descend -> grasp -> lift (success ends the episode) -> hold.
#include <cmath>

#include "envs/experts/scene_lookup.h"
#include "envs/experts/task_experts.h"
#include "envs/experts/waypoint_expert.h"

namespace qwm::envs::experts {
namespace {

class LiftExpert final : public WaypointExpert {
 public:
  LiftExpert(const Skill& skill, uint64_t seed) : WaypointExpert(skill, seed) {}

 private:
  void begin(const Observation&, Env& env, const Gripper&) override {
    cube_ = find_body(env, {"cube"});
  }

  Waypoint plan(const Observation&, Env& env, const Gripper& gripper) override {
    const Pose cube = body_pose(env, cube_);
    // The cube looks the same every quarter turn: close on whichever pair of faces is nearest.
    const double heading = nearest_finger_heading(gripper, std::atan2(cube.rot[3], cube.rot[0]), M_PI / 2);
    PickPlan pick_plan;
    pick_plan.grasp.pos = cube.pos;
    pick_plan.grasp.rot = top_down(heading);
    pick_plan.object_z = cube.pos[2];
    pick_plan.lift_height = 0.12;
    if (current_phase() != Phase::carry) {
      if (auto waypoint = pick(pick_plan, gripper)) return *waypoint;
      enter(Phase::carry);
      hold_ = gripper.site;
      hold_.pos[2] = grasp_site_z() + 0.15;
    }
    if (!still_held(cube.pos[2], gripper)) return retry_from(gripper);
    Waypoint hold;  // success ends the episode as soon as the cube clears the table by 4 cm
    hold.target = hold_;
    hold.gripper = 1;
    return hold;
  }

  int cube_ = -1;
  Pose hold_;
};

}  // namespace

std::unique_ptr<Expert> make_lift_expert(const Skill& skill, uint64_t seed) {
  return std::make_unique<LiftExpert>(skill, seed);
}

}  // namespace qwm::envs::experts
