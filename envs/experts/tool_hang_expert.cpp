// Tool hang: two picks. Stage 1 picks the frame (lying flat) by its shaft, turns it upright about
// the finger axis, lowers its tip into the stand's mount and lets go. Stage 2 picks the tool by its
// handle, turns the ring's axis along the frame's hook line, threads the ring on from the line's
// free end, slides it toward the shaft and lets go.
// Phases per stage: approach -> descend -> grasp -> lift -> carry -> align -> insert -> release -> retreat.
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <mujoco/mujoco.h>

#include "envs/experts/scene_lookup.h"
#include "envs/experts/task_experts.h"
#include "envs/experts/waypoint_expert.h"

namespace qwm::envs::experts {
namespace {

constexpr double kShaftHalf = 0.09;          // frame shaft half length (local z)
constexpr double kFrameGraspZ = 0.02;        // grasp the shaft this far above its centre
constexpr double kToolHandleGraspX = 0.0655; // middle of the tool handle (local x)

int site_id(const Env& env, const char* name) {
  const int id = mj_name2id(env.model(), mjOBJ_SITE, name);
  if (id < 0) throw std::runtime_error(std::string("scripted expert: the tool_hang scene has no site '") + name + "'");
  return id;
}

Vec3 site_position(const Env& env, int site) {
  const double* p = env.data()->site_xpos + 3 * site;
  return {p[0], p[1], p[2]};
}

class ToolHangExpert final : public WaypointExpert {
 public:
  ToolHangExpert(const Skill& skill, uint64_t seed) : WaypointExpert(skill, seed) {}

 private:
  void begin(const Observation&, Env& env, const Gripper&) override {
    frame_ = find_body(env, {"frame"});
    tool_ = find_body(env, {"tool"});
    mount_ = site_id(env, "stand_mount_site");
    tip_ = site_id(env, "frame_tip");
    hook_start_ = site_id(env, "frame_hook_start");
    hook_end_ = site_id(env, "frame_hook_end");
    const int mount_wall = find_geom(env, {"stand_mount_px"});
    mount_top_ = geom_pose(env, mount_wall).pos[2] + geom_size(env, mount_wall)[2];
    table_z_ = body_pose(env, frame_).pos[2];
    stage_tool_ = false;
  }

  Waypoint plan(const Observation&, Env& env, const Gripper& gripper) override {
    return stage_tool_ ? plan_tool(env, gripper) : plan_frame(env, gripper);
  }

  Waypoint hold_open(const Gripper& gripper, int settle, Phase next) {
    Waypoint w;
    w.gripper = -1;
    w.target = gripper.site;
    w.allow_pause = false;
    w.allow_noise = false;
    if (phase_steps() >= settle_steps(settle)) enter(next);
    return w;
  }

  Waypoint plan_frame(Env& env, const Gripper& gripper) {
    const Pose frame = body_pose(env, frame_);
    const Vec3 shaft = column(frame.rot, 2);
    switch (current_phase()) {
      case Phase::approach:
      case Phase::descend:
      case Phase::grasp:
      case Phase::lift:
      case Phase::retry: {
        PickPlan p;
        p.grasp.pos = add(frame.pos, scale(shaft, kFrameGraspZ));
        p.grasp.pos[2] = frame.pos[2] + 0.006;  // pads just clear the table
        // Close across the shaft: fingers perpendicular to it in the table plane.
        p.grasp.rot = top_down(nearest_finger_heading(gripper, heading(shaft) + M_PI / 2, M_PI));
        p.object_z = frame.pos[2];
        p.lift_height = 0.16;  // the shaft swings 11 cm below the grasp when it turns upright
        if (auto w = pick(p, gripper)) return *w;
        enter(Phase::carry);
        [[fallthrough]];
      }
      case Phase::carry:
      case Phase::align:
      case Phase::insert: {
        if (!still_held(frame.pos[2], gripper) && current_phase() != Phase::insert) return retry_from(gripper);
        // Upright: local z up, local x (the arm) kept at its current heading.
        const Vec3 arm = column(frame.rot, 0);
        const Vec3 x{arm[0], arm[1], 0};
        const Vec3 up{0, 0, 1};
        Pose target;
        target.rot = from_columns(normalized(x), cross(up, normalized(x)), up);
        const Vec3 mount = site_position(env, mount_);
        const Vec3 tip = site_position(env, tip_);
        const Phase phase = current_phase();
        double tip_z = mount_top_ + (phase == Phase::carry ? 0.05 : 0.015);
        if (phase == Phase::insert) tip_z = mount[2] + 0.008;
        target.pos = {mount[0], mount[1], tip_z + kShaftHalf};
        const bool upright = column(frame.rot, 2)[2] > std::cos(0.08);
        if (phase == Phase::carry && !upright) target.pos = {frame.pos[0], frame.pos[1], std::max(frame.pos[2], mount_top_ + 0.05 + kShaftHalf)};
        Waypoint w;
        w.gripper = 1;
        w.target = compose(target, relative(frame, gripper.site));
        w.speed_cap = phase == Phase::carry ? 0.6 : 0.4;
        w.rotation_cap = 0.15;  // turn the 18 cm frame slowly: a fast swing pulls it out of the fingers
        w.allow_noise = phase == Phase::carry;
        w.allow_pause = phase != Phase::insert;
        const double xy_error = std::hypot(tip[0] - mount[0], tip[1] - mount[1]);
        if (phase == Phase::carry && upright && xy_error < 0.01 && tip[2] > mount_top_ + 0.01) enter(Phase::align);
        if (phase == Phase::carry && phase_steps() > 250) enter(Phase::align);
        if (phase == Phase::align && ((xy_error < 0.002 && phase_steps() > 3) || phase_steps() > 100)) enter(Phase::insert);
        if (phase == Phase::insert && (tip[2] < mount[2] + 0.012 || phase_steps() > 80)) enter(Phase::release);
        return w;
      }
      case Phase::release:
        return hold_open(gripper, 10, Phase::retreat);
      default: {  // retreat: back out along the fingers, then start the tool stage
        Waypoint w;
        w.gripper = -1;
        w.target = gripper.site;
        w.target.pos = add(retreat_from_, scale(gripper.approach_axis, -0.10));
        if (phase_steps() == 1) retreat_from_ = gripper.site.pos;
        w.target.pos = add(retreat_from_, scale(gripper.approach_axis, -0.10));
        w.target.pos[2] = std::max(w.target.pos[2], retreat_from_[2] + 0.05);
        if (reached(w, gripper) || phase_steps() > 40) {
          stage_tool_ = true;
          enter(Phase::approach);
        }
        return w;
      }
    }
  }

  Waypoint plan_tool(Env& env, const Gripper& gripper) {
    const Pose tool = body_pose(env, tool_);
    const Vec3 start = site_position(env, hook_start_), end = site_position(env, hook_end_);
    const Vec3 line = normalized(sub(end, start));
    switch (current_phase()) {
      case Phase::approach:
      case Phase::descend:
      case Phase::grasp:
      case Phase::lift:
      case Phase::retry: {
        const Vec3 handle = column(tool.rot, 0), across = column(tool.rot, 1);
        PickPlan p;
        p.grasp.pos = add(tool.pos, scale(handle, kToolHandleGraspX));
        p.grasp.pos[2] = table_z_ + 0.003;
        p.grasp.rot = top_down(nearest_finger_heading(gripper, heading(across), M_PI));
        p.object_z = tool.pos[2];
        p.lift_height = 0.2;
        if (auto w = pick(p, gripper)) return *w;
        enter(Phase::carry);
        [[fallthrough]];
      }
      case Phase::carry:
      case Phase::align:
      case Phase::insert: {
        if (!still_held(tool.pos[2], gripper)) return retry_from(gripper);
        // Ring axis (local z) along the hook line, handle (local x) hanging down.
        Pose target;
        const Vec3 down{0, 0, -1};
        target.rot = from_columns(down, cross(line, down), line);
        const Phase phase = current_phase();
        const double length = norm(sub(end, start));
        Vec3 ring = add(end, scale(line, phase == Phase::carry ? 0.06 : 0.02));
        if (phase == Phase::insert) ring = add(start, scale(line, 0.5 * length));
        target.pos = ring;
        Waypoint w;
        w.gripper = 1;
        w.target = compose(target, relative(tool, gripper.site));
        w.speed_cap = phase == Phase::carry ? 1.0 : 0.3;
        w.allow_noise = phase == Phase::carry;
        w.allow_pause = phase != Phase::insert;
        const double error = norm(sub(tool.pos, target.pos));
        const double turn = rotation_angle(target.rot, tool.rot);
        if (phase == Phase::carry && ((error < 0.01 && turn < 0.1) || phase_steps() > 250)) enter(Phase::align);
        if (phase == Phase::align && ((error < 0.003 && turn < 0.05) || phase_steps() > 100)) enter(Phase::insert);
        if (phase == Phase::insert && (error < 0.005 || phase_steps() > 120)) enter(Phase::release);
        return w;
      }
      case Phase::release:
        return hold_open(gripper, 10, Phase::retreat);
      default: {
        Waypoint w;
        w.gripper = -1;
        w.target = gripper.site;
        w.target.pos = add(gripper.site.pos, scale(gripper.approach_axis, -0.1));
        return w;
      }
    }
  }

  int frame_ = -1, tool_ = -1, mount_ = -1, tip_ = -1, hook_start_ = -1, hook_end_ = -1;
  double mount_top_ = 0, table_z_ = 0;
  bool stage_tool_ = false;
  Vec3 retreat_from_{};
};

}  // namespace

std::unique_ptr<Expert> make_tool_hang_expert(const Skill& skill, uint64_t seed) {
  return std::make_unique<ToolHangExpert>(skill, seed);
}

}  // namespace qwm::envs::experts
