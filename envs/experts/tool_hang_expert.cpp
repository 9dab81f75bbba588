// Tool hang: two picks. Stage 1 picks the frame (lying flat) by its shaft, carries it flat high
// over the stand's mount, turns it upright there about the grip site (arm pointing -y), lowers its
// tip into the mount and lets go. Stage 2 picks the tool by its handle and, while carrying it,
// turns it so the handle hangs down and the ring's axis lies along the frame's hook arm; it brings
// the ring in line with the arm just beyond its free end, threads it on over the hook, slides it
// toward the shaft and lets go: the ring drops onto the arm.
// Phases per stage: approach -> descend -> grasp -> lift -> carry -> align -> insert -> release ->
// retreat (then done).
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <mujoco/mujoco.h>

#include "envs/experts/scene_lookup.h"
#include "envs/experts/task_experts.h"
#include "envs/experts/waypoint_expert.h"

namespace qwm::envs::experts {
namespace {

constexpr double kShaftHalf = 0.09;            // frame shaft half length (local z), tip at -z
constexpr double kFrameGraspZ = 0.02;          // grasp the shaft this far above its centre
constexpr double kToolHandleGraspX = 0.0655;   // middle of the tool handle (local x)
constexpr double kPadClearance = 0.011;        // grip site this high above the table: pads just clear it
constexpr double kThreadLift = 0.003;          // ring centre this far above the arm's axis while threading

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
    table_z_ = geom_pose(env, find_geom(env, {"table_collision"})).pos[2];
    // The upright frame's arm points -y: the frame goes in with the fingers pointing back at the
    // robot, the tool goes on with them pointing +y (the wrist has room for both there).
    arm_heading_ = {0, -1, 0};
    stage_tool_ = false;
    turned_ = false;
  }

  Waypoint plan(const Observation&, Env& env, const Gripper& gripper) override {
    return stage_tool_ ? plan_tool(env, gripper) : plan_frame(env, gripper);
  }

  // Held: the grasped point of the object stays between the fingers.
  bool holds(const Pose& object, const Vec3& local_grasp, const Gripper& gripper) const {
    const Vec3 grasp = add(object.pos, rotate(object.rot, local_grasp));
    return norm(sub(grasp, gripper.site.pos)) < 0.03 && gripper.opening > 0.002;
  }

  Waypoint hold_open(const Gripper& gripper, int settle, Phase next) {
    Waypoint w;
    w.gripper = -1;
    w.target = gripper.site;
    w.allow_pause = false;
    w.allow_noise = false;
    if (phase_steps() >= settle_steps(settle)) {
      enter(next);
      retreat_from_ = gripper.site.pos;
    }
    return w;
  }

  // Back out along the fingers (and up), then run `then`.
  template <typename Then>
  Waypoint retreat(const Gripper& gripper, double back, double up, Then then) {
    Waypoint w;
    w.gripper = -1;
    w.target = gripper.site;
    w.target.pos = add(retreat_from_, scale(gripper.approach_axis, -back));
    w.target.pos[2] = std::max(w.target.pos[2], retreat_from_[2] + up);
    w.pos_tolerance = 0.02;
    w.allow_noise = false;
    if (reached(w, gripper) || phase_steps() > 40) then();
    return w;
  }

  Waypoint plan_frame(Env& env, const Gripper& gripper) {
    const Pose frame = body_pose(env, frame_);
    const Vec3 shaft = column(frame.rot, 2);
    const Vec3 grasp_local{0, 0, kFrameGraspZ};
    switch (current_phase()) {
      case Phase::approach:
      case Phase::descend:
      case Phase::grasp:
      case Phase::lift:
      case Phase::retry: {
        PickPlan p;
        p.grasp.pos = add(frame.pos, scale(shaft, kFrameGraspZ));
        p.grasp.pos[2] = table_z_ + kPadClearance;
        // Close across the shaft: fingers perpendicular to it in the table plane.
        p.grasp.rot = top_down(nearest_finger_heading(gripper, heading(shaft) + M_PI / 2, M_PI));
        p.object_z = frame.pos[2];
        p.lift_height = 0.17;  // upright, the tip hangs 11 cm below the grasp
        p.grasp_steps = 14;    // the fingers must be closed on the 12 mm shaft before it lifts
        if (auto w = pick(p, gripper)) return *w;
        enter(Phase::carry);
        over_mount_ = turned_ = false;
        carry_rot_ = gripper.site.rot;
        [[fallthrough]];
      }
      case Phase::carry:
      case Phase::align:
      case Phase::insert: {
        const Phase phase = current_phase();
        if (!holds(frame, grasp_local, gripper) && phase != Phase::insert) return retry_from(gripper);
        // Upright: local z up, local x (the arm) along arm_heading_.
        const Vec3 up{0, 0, 1};
        Pose target;
        target.rot = from_columns(arm_heading_, cross(up, arm_heading_), up);
        const Vec3 mount = site_position(env, mount_);
        const Vec3 tip = site_position(env, tip_);
        double tip_z = mount_top_ + (phase == Phase::carry ? 0.03 : 0.01);
        if (phase == Phase::insert) tip_z = mount[2] - 0.01;  // aim below the floor: it stops the tip
        target.pos = {mount[0], mount[1], tip_z + kShaftHalf};
        Waypoint w;
        w.gripper = 1;
        w.target = compose(target, relative(frame, gripper.site));
        const double turn = rotation_angle(target.rot, frame.rot);
        if (!turned_) {
          // Carry it flat (fingers down) high over the mount, then turn it there about the grip
          // site: the tip swings down above the mount and the wrist turns where the arm has room.
          w.target.pos = {mount[0], mount[1], mount_top_ + kShaftHalf + kFrameGraspZ + 0.09};
          if (!over_mount_) {
            w.target.rot = carry_rot_;
            if (norm(sub(w.target.pos, gripper.site.pos)) < 0.05) over_mount_ = true;
          }
          if (turn < 0.08) turned_ = true;
        }
        w.speed_cap = phase == Phase::carry ? (turned_ ? 0.7 : 1.0) : (phase == Phase::insert ? 0.5 : 0.35);
        w.rotation_cap = 0.5;  // turn the 18 cm frame at half speed: a fast swing pulls it out of the fingers
        w.allow_noise = phase == Phase::carry;
        w.allow_pause = phase != Phase::insert;
        const double xy_error = std::hypot(tip[0] - mount[0], tip[1] - mount[1]);
        const double tip_height = tip[2] - mount_top_;
        if (phase == Phase::carry && turned_ && xy_error < 0.006 && std::abs(tip_height - 0.03) < 0.01) enter(Phase::align);
        if (phase == Phase::carry && phase_steps() > 200) enter(Phase::align);
        if (phase == Phase::align && ((xy_error < 0.0025 && turn < 0.05 && tip_height < 0.016) || phase_steps() > 60))
          enter(Phase::insert);
        if (phase == Phase::insert && (tip[2] < mount[2] + 0.008 || phase_steps() > 60)) enter(Phase::release);
        return w;
      }
      case Phase::release:
        return hold_open(gripper, 8, Phase::retreat);
      default:  // retreat, then the tool stage
        return retreat(gripper, 0.08, 0.04, [this] {
          stage_tool_ = true;
          enter(Phase::approach);
        });
    }
  }

  Waypoint plan_tool(Env& env, const Gripper& gripper) {
    const Pose tool = body_pose(env, tool_);
    const Vec3 start = site_position(env, hook_start_), end = site_position(env, hook_end_);
    const Vec3 line = normalized(sub(end, start));
    const Vec3 grasp_local{kToolHandleGraspX, 0, 0};
    switch (current_phase()) {
      case Phase::approach:
      case Phase::descend:
      case Phase::grasp:
      case Phase::lift:
      case Phase::retry: {
        const Vec3 handle = column(tool.rot, 0), across = column(tool.rot, 1);
        PickPlan p;
        p.grasp.pos = add(tool.pos, scale(handle, kToolHandleGraspX));
        p.grasp.pos[2] = table_z_ + kPadClearance;
        p.grasp.rot = top_down(nearest_finger_heading(gripper, heading(across), M_PI));
        p.object_z = tool.pos[2];
        p.lift_height = 0.16;  // turned, the handle hangs 7 cm below the grasp
        p.grasp_steps = 14;
        if (auto w = pick(p, gripper)) return *w;
        enter(Phase::carry);
        [[fallthrough]];
      }
      case Phase::carry:
      case Phase::align:
      case Phase::insert: {
        const Phase phase = current_phase();
        if (!holds(tool, grasp_local, gripper)) return retry_from(gripper);
        // Ring axis (local z) along the hook line, handle (local x) hanging down.
        Pose target;
        const Vec3 down{0, 0, -1};
        target.rot = from_columns(down, normalized(cross(line, down)), line);
        const double length = norm(sub(end, start));
        const Vec3 lift{0, 0, kThreadLift};
        // Carry: turn while moving to a point 6 cm beyond the free end and 3 cm above the line,
        // clear of the hook; align: ring in line just off the end; insert: slide along.
        Vec3 ring = add(add(end, scale(line, phase == Phase::carry ? 0.06 : 0.02)), lift);
        if (phase == Phase::carry) ring[2] += 0.03;
        if (phase == Phase::insert) {
          // A target 1.2 cm ahead of the ring along the line (never past 30 % of the arm): the hand
          // then never lags far behind, and the ring stays centred on the arm as it slides.
          const double ring_along = dot(sub(tool.pos, start), line);
          ring = add(add(start, scale(line, std::max(0.3 * length, ring_along - 0.012))), lift);
        }
        target.pos = ring;
        Waypoint w;
        w.gripper = 1;
        w.target = compose(target, relative(tool, gripper.site));
        const double turn = rotation_angle(target.rot, tool.rot);
        w.speed_cap = phase == Phase::carry ? 0.8 : (phase == Phase::align ? 0.3 : 0.25);
        w.rotation_cap = 0.4;
        w.allow_noise = phase == Phase::carry;
        w.allow_pause = phase != Phase::insert;
        const Vec3 offset = sub(tool.pos, target.pos);
        // Error across the line (what must be small to pass over the hook) and along it.
        const double along = dot(offset, line);
        const double across_error = norm(sub(offset, scale(line, along)));
        if (phase == Phase::carry && turn < 0.08 && norm(offset) < 0.01) enter(Phase::align);
        if (phase == Phase::carry && phase_steps() > 200) enter(Phase::align);
        if (phase == Phase::align && ((across_error < 0.002 && std::abs(along) < 0.005 && turn < 0.05) || phase_steps() > 80)) {
          enter(Phase::insert);
          insert_hook_ = start;
        }
        // The ring caught on the hook and is dragging the frame: back out and align again.
        if (phase == Phase::insert && norm(sub(start, insert_hook_)) > 0.004) {
          enter(Phase::align);
          count_retry();
        }
        // Let go once the ring is past the middle of the arm.
        if (current_phase() == Phase::insert && (dot(sub(tool.pos, start), line) < 0.5 * length || phase_steps() > 120))
          enter(Phase::release);
        return w;
      }
      case Phase::release:
        return hold_open(gripper, 8, Phase::retreat);
      case Phase::retreat:
        return retreat(gripper, 0.1, 0.0, [this] { enter(Phase::done); });
      default:  // done: stay clear, open
        return hold_open(gripper, 1 << 30, Phase::done);
    }
  }

  int frame_ = -1, tool_ = -1, mount_ = -1, tip_ = -1, hook_start_ = -1, hook_end_ = -1;
  double mount_top_ = 0, table_z_ = 0;
  Vec3 arm_heading_{-1, 0, 0};
  bool stage_tool_ = false, over_mount_ = false, turned_ = false;
  Mat3 carry_rot_{};
  Vec3 retreat_from_{}, insert_hook_{};
};

}  // namespace

std::unique_ptr<Expert> make_tool_hang_expert(const Skill& skill, uint64_t seed) {
  return std::make_unique<ToolHangExpert>(skill, seed);
}

}  // namespace qwm::envs::experts
