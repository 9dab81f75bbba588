// Scripted experts of the pixel tasks (docs/envs.md "Pixel tasks"):
//   place (libero_2, libero_29, libero_60, libero_79): pick the object, carry it above the
//     container, lower it until it clears the rim, let go, back away;
//   close (libero_28): come down in front of the open drawer's handle and push it shut.
// Bowls are taken by the rim on the side facing the robot (one finger inside); the book across
// its width, then turned so that it lies along its compartment.
#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "envs/experts/scene_lookup.h"
#include "envs/experts/task_experts.h"
#include "envs/experts/waypoint_expert.h"
#include "envs/tasks/libero_objects.h"

namespace qwm::envs::experts {
namespace {

using tasks::kBowlWallCapsules;

// Where an object goes: the pose of its origin (bottom centre) at release, and how high the
// container's rim is (the object is carried above it).
struct Drop {
  Pose object;       // target pose of the object's origin, at the release height
  double carry_z;    // object origin height while carrying across
};

class PlaceExpert : public WaypointExpert {
 public:
  PlaceExpert(const Skill& skill, uint64_t seed) : WaypointExpert(skill, seed) {}

 protected:
  virtual PickPlan pick_plan(Env& env, const Gripper& gripper) = 0;
  virtual Drop drop(Env& env, const Pose& held_object) = 0;
  int object_ = -1;

 private:
  Waypoint plan(const Observation&, Env& env, const Gripper& gripper) override {
    const Pose object = body_pose(env, object_);
    const Phase phase = current_phase();
    if (phase == Phase::approach || phase == Phase::descend || phase == Phase::grasp || phase == Phase::lift ||
        phase == Phase::retry) {
      const PickPlan plan = pick_plan(env, gripper);
      if (auto waypoint = pick(plan, gripper)) return *waypoint;
      held_ = relative(gripper.site, object);  // the object in the grip-site frame, kept while carried
      enter(Phase::carry);
    }
    if (current_phase() == Phase::carry || current_phase() == Phase::insert) {
      if (!still_held(object.pos[2], gripper)) return retry_from(gripper);
      const Drop target = drop(env, object);
      Pose object_target = target.object;
      Waypoint w;
      w.gripper = 1;
      w.allow_pause = current_phase() == Phase::carry;
      if (current_phase() == Phase::carry) {
        // Rise first, then cross at the carry height, so the object never sweeps the rim.
        object_target.pos[2] = target.carry_z;
        const Vec3 across = sub(object_target.pos, object.pos);
        if (object.pos[2] < target.carry_z - 0.03 && std::hypot(across[0], across[1]) > 0.04) {
          object_target.pos = object.pos;
          object_target.pos[2] = target.carry_z;
          object_target.rot = object.rot;
        }
        w.target = compose(object_target, inverse(held_));
        w.pos_tolerance = 0.012;
        w.rot_tolerance = 0.08;
        w.rotation_cap = 0.5;
        if ((reached(w, gripper) && std::abs(object.pos[2] - target.carry_z) < 0.02 &&
             std::hypot(across[0], across[1]) < 0.015) || phase_steps() > 250) {
          enter(Phase::insert);
        }
        return w;
      }
      w.target = compose(object_target, inverse(held_));
      w.pos_tolerance = 0.006;
      w.speed_cap = 0.5;
      w.allow_noise = false;
      if (reached(w, gripper) || phase_steps() > 80) {
        enter(Phase::release);
        release_pose_ = gripper.site;
      }
      return w;
    }
    Waypoint w;
    w.target = release_pose_;
    w.allow_pause = false;
    w.allow_noise = false;
    if (current_phase() == Phase::release) {
      w.gripper = -1;
      if (phase_steps() >= settle_steps(10)) enter(Phase::retreat);
      return w;
    }
    w.target.pos[2] = release_pose_.pos[2] + 0.12;  // back away upward; the object settles
    return w;
  }

  Pose held_, release_pose_;
};

// Bowls are taken by the rim: the wall capsule nearest the robot, the fingers across the wall.
class BowlExpert : public PlaceExpert {
 public:
  using PlaceExpert::PlaceExpert;

 protected:
  PickPlan pick_plan(Env& env, const Gripper& gripper) override {
    const Pose bowl = body_pose(env, object_);
    Vec3 radial{-1, 0, 0};
    double best = -2;
    for (int k = 0; k < kBowlWallCapsules; ++k) {
      const double angle = k * 2 * M_PI / kBowlWallCapsules;
      const Vec3 direction = rotate(bowl.rot, Vec3{std::cos(angle), std::sin(angle), 0});
      if (-direction[0] > best) best = -direction[0], radial = direction;  // most toward -x
    }
    PickPlan plan;
    plan.grasp.pos = add(bowl.pos, scale(radial, tasks::kBowlWallRadius));
    plan.grasp.pos[2] = bowl.pos[2] + tasks::kBowlHeight - 0.014;
    plan.grasp.rot = top_down(nearest_finger_heading(gripper, std::atan2(radial[1], radial[0]), M_PI));
    plan.approach_height = 0.08;
    plan.lift_height = 0.10;
    plan.object_z = bowl.pos[2];
    plan.grasp_steps = 10;
    return plan;
  }
};

// libero_2, libero_29: into the open top drawer, over the part of it that sticks out.
class BowlInDrawerExpert final : public BowlExpert {
 public:
  using BowlExpert::BowlExpert;

 private:
  void begin(const Observation&, Env& env, const Gripper&) override {
    object_ = find_body(env, {"akita_black_bowl_1"});
    drawer_ = find_body(env, {"top_drawer"});
    const mjModel* m = env.model();
    drawer_joint_ = m->body_jntadr[drawer_];
  }

  Drop drop(Env& env, const Pose& held) override {
    const Pose drawer = body_pose(env, drawer_);
    const double opening = env.data()->qpos[env.model()->jnt_qposadr[drawer_joint_]];
    // The drawer frame: the cabinet front (its lid's edge) is at x = -0.10 + opening.
    const double x = (tasks::kDrawerInsideLow[0] + (-0.10 + opening)) / 2;
    Drop out;
    out.object.pos = add(drawer.pos, rotate(drawer.rot, Vec3{x, 0, 0}));
    out.object.pos[2] = drawer.pos[2] + tasks::kDrawerWallTop + 0.012;
    out.object.rot = held.rot;
    out.carry_z = drawer.pos[2] + tasks::kDrawerWallTop + 0.05;
    return out;
  }

  int drawer_ = -1, drawer_joint_ = -1;
};

// libero_60: the left bowl into the tray.
class BowlInTrayExpert final : public BowlExpert {
 public:
  using BowlExpert::BowlExpert;

 private:
  void begin(const Observation&, Env& env, const Gripper&) override {
    object_ = find_body(env, {"akita_black_bowl_1"});
    tray_ = find_body(env, {"wooden_tray_1"});
  }

  Drop drop(Env& env, const Pose& held) override {
    const Pose tray = body_pose(env, tray_);
    Drop out;
    out.object.pos = tray.pos;
    out.object.pos[2] = tray.pos[2] + 0.012 + 0.012;
    out.object.rot = held.rot;
    out.carry_z = tray.pos[2] + 0.08;
    return out;
  }

  int tray_ = -1;
};

// libero_79: the book across its width, laid along the caddy's left compartment.
class BookInCaddyExpert final : public PlaceExpert {
 public:
  using PlaceExpert::PlaceExpert;

 private:
  void begin(const Observation&, Env& env, const Gripper&) override {
    object_ = find_body(env, {"black_book_1"});
    caddy_ = find_body(env, {"desk_caddy_1"});
  }

  PickPlan pick_plan(Env& env, const Gripper& gripper) override {
    const Pose book = body_pose(env, object_);
    const Vec3 width_axis = column(book.rot, 1);
    PickPlan plan;
    plan.grasp.pos = book.pos;
    plan.grasp.pos[2] += tasks::kBookHalf[2] + 0.004;
    plan.grasp.rot = top_down(nearest_finger_heading(gripper, std::atan2(width_axis[1], width_axis[0]), M_PI));
    plan.approach_height = 0.08;
    plan.lift_height = 0.12;
    plan.object_z = book.pos[2];
    plan.grasp_steps = 10;
    return plan;
  }

  Drop drop(Env& env, const Pose& held) override {
    const Pose caddy = body_pose(env, caddy_);
    const Vec3 centre{0, (tasks::kCaddyLeftLow[1] + tasks::kCaddyLeftHigh[1]) / 2, 0};
    Drop out;
    out.object.pos = add(caddy.pos, rotate(caddy.rot, centre));
    out.object.pos[2] = caddy.pos[2] + 0.064 + 0.006;
    // Along the compartment: the book's long axis (its x) on the caddy's y, whichever way round
    // needs the smaller turn from how it is held now.
    const Vec3 along = column(caddy.rot, 1);
    const double target_yaw = closest_equivalent(std::atan2(along[1], along[0]), M_PI,
                                                 std::atan2(held.rot[3], held.rot[0]));
    out.object.rot = rot_z(target_yaw);
    out.carry_z = caddy.pos[2] + 0.064 + 0.04;
    return out;
  }

  int caddy_ = -1;
};

// libero_28: push the open top drawer shut by its handle.
class CloseDrawerExpert final : public WaypointExpert {
 public:
  CloseDrawerExpert(const Skill& skill, uint64_t seed) : WaypointExpert(skill, seed) {}

 private:
  void begin(const Observation&, Env& env, const Gripper& gripper) override {
    drawer_ = find_body(env, {"top_drawer"});
    heading_ = nearest_finger_heading(gripper, M_PI / 2, M_PI);  // fingers across the handle
  }

  Waypoint plan(const Observation&, Env& env, const Gripper& gripper) override {
    const Pose drawer = body_pose(env, drawer_);
    // The handle's front, in world coordinates; the hand comes down just in front of it.
    const Vec3 handle = add(drawer.pos, rotate(drawer.rot, Vec3{-0.132, 0, tasks::kDrawerHandleZ}));
    const Vec3 push_dir = rotate(drawer.rot, Vec3{1, 0, 0});
    Waypoint w;
    w.gripper = 1;  // closed fingers push as one block
    w.target.rot = top_down(heading_);
    switch (current_phase()) {
      case Phase::approach:
        w.target.pos = add(handle, add(scale(push_dir, -0.05), Vec3{0, 0, 0.10}));
        w.pos_tolerance = 0.015;
        if (reached(w, gripper) || phase_steps() > 150) enter(Phase::descend);
        return w;
      case Phase::descend:
        w.target.pos = add(handle, scale(push_dir, -0.03));
        w.pos_tolerance = 0.008;
        w.speed_cap = 0.6;
        if (reached(w, gripper) || phase_steps() > 80) enter(Phase::insert);
        return w;
      default:
        // Keep pushing a little beyond the handle until the drawer is shut (success ends it).
        w.target.pos = add(handle, scale(push_dir, 0.02));
        w.speed_cap = 0.6;
        w.allow_pause = false;
        return w;
    }
  }

  int drawer_ = -1;
  double heading_ = 0;
};

}  // namespace

std::unique_ptr<Expert> make_bowl_in_drawer_expert(const Skill& skill, uint64_t seed) {
  return std::make_unique<BowlInDrawerExpert>(skill, seed);
}
std::unique_ptr<Expert> make_close_drawer_expert(const Skill& skill, uint64_t seed) {
  return std::make_unique<CloseDrawerExpert>(skill, seed);
}
std::unique_ptr<Expert> make_bowl_in_tray_expert(const Skill& skill, uint64_t seed) {
  return std::make_unique<BowlInTrayExpert>(skill, seed);
}
std::unique_ptr<Expert> make_book_in_caddy_expert(const Skill& skill, uint64_t seed) {
  return std::make_unique<BookInCaddyExpert>(skill, seed);
}

}  // namespace qwm::envs::experts
