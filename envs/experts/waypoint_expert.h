#pragma once
// The machinery every scripted expert shares: a phase state machine, proportional control of the
// grip site toward a waypoint through the 7-D OSC action (clipped), the skill effects (speed caps,
// correlated action noise, hesitations, deliberate missed grasps), and a reusable pick sequence
// approach -> descend -> grasp -> lift with a lift check that retries a failed grasp.
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "envs/experts/expert.h"
#include "envs/experts/pose_math.h"
#include "envs/experts/skill.h"

namespace qwm::envs::experts {

enum class Phase { approach, descend, grasp, lift, carry, align, insert, release, retreat, retry, done };
std::string phase_name(Phase phase);

// The gripper as the expert sees it, all in world coordinates.
struct Gripper {
  Pose site;            // grip_site pose (the OSC controls this point)
  Vec3 approach_axis;   // from the hand toward the fingertips
  Vec3 finger_axis;     // the line the fingers close along
  double opening = 0;   // finger gap (m), from robot0_gripper_qpos
};

struct Waypoint {
  Pose target;                  // where the grip site should go
  double gripper = -1;          // -1 open, +1 close
  double pos_tolerance = 0.01;  // m, for reached()
  double rot_tolerance = 0.1;   // rad, for reached()
  double speed_cap = 1.0;       // extra translation cap (fraction of the skill's) for careful moves
  double rotation_cap = 1.0;    // extra rotation cap, e.g. to turn a long object without flinging it
  bool allow_pause = true;      // hesitations allowed here (never while closing or inserting)
  bool allow_noise = true;
};

// Where and how to pick an object: the grip-site pose that grasps it and the height to clear.
struct PickPlan {
  Pose grasp;                    // grip-site pose at the grasp (fingers around the object)
  double approach_height = 0.08; // approach from this far above the grasp
  double lift_height = 0.10;     // lift the grip site this far above the grasp height
  double object_z = 0;           // current height of the object's reference point
  int grasp_steps = 8;           // actions spent closing before the lift (scaled by the skill)
};

class WaypointExpert : public qwm::envs::Expert {
 public:
  std::vector<double> act(const Observation& obs, Env& env) final;
  std::string tag() const final { return skill_.tag; }
  std::string phase() const final { return phase_name(phase_); }
  int retries() const final { return retries_; }

 protected:
  WaypointExpert(Skill skill, uint64_t seed);

  // Called on the first act() of an episode (after env.reset), before plan().
  virtual void begin(const Observation& obs, Env& env, const Gripper& gripper) = 0;
  // The waypoint of the current phase; change phase with enter().
  virtual Waypoint plan(const Observation& obs, Env& env, const Gripper& gripper) = 0;

  void enter(Phase next);
  Phase current_phase() const { return phase_; }
  int phase_steps() const { return phase_steps_; }  // act() calls since entering the phase
  bool reached(const Waypoint& waypoint, const Gripper& gripper) const;
  const Skill& skill() const { return skill_; }
  std::mt19937_64& rng() { return rng_; }
  int settle_steps(int base) const;
  void count_retry() { ++retries_; }

  // Grip-site rotation pointing the fingers straight down (approach axis = world -z) with the
  // finger axis at `finger_heading` (rad, about world z).
  Mat3 top_down(double finger_heading) const;
  // As top_down, with the approach axis leaned by `tilt` (rad) about the finger axis toward the
  // horizontal direction `outward`: reaching far targets with the wrist leaned out gains ~0.1 m.
  Mat3 tilted_down(double finger_heading, double tilt, const Vec3& outward) const;
  // Of the headings `heading + k * period`, the one closest to the fingers' heading at the start
  // of the episode (the finger axis is a line, so any grasp has at least a pi symmetry).
  double nearest_finger_heading(const Gripper& gripper, double heading, double period) const;

  // The shared pick sequence over phases approach, descend, grasp, lift (and retry). Returns the
  // waypoint to follow, or nullopt once the object is lifted (the caller moves on, e.g. carry).
  // `object_z0` is remembered at grasp time to tell a lifted object from a missed one.
  std::optional<Waypoint> pick(const PickPlan& plan, const Gripper& gripper);
  // After a pick: true if the object hangs from the gripper (still above its grasp-time height).
  bool still_held(double object_z, const Gripper& gripper) const;
  // Open the gripper and back away upward; returns to `approach` and counts a retry.
  Waypoint retry_from(const Gripper& gripper);

  // Height reference taken at the start of the grasp phase.
  double grasp_object_z() const { return grasp_object_z_; }
  double grasp_site_z() const { return grasp_site_z_; }

 private:
  Gripper read_gripper(const Observation& obs, Env& env);
  void locate_gripper(Env& env);
  std::vector<double> to_action(const Waypoint& waypoint, const Gripper& gripper);

  Skill skill_;
  std::mt19937_64 rng_;
  Phase phase_ = Phase::approach;
  int phase_steps_ = 0;
  int retries_ = 0;
  bool begun_ = false;
  int last_step_seen_ = -1;

  // Gripper geometry in the grip-site frame (found once from the MuJoCo model).
  int grip_site_ = -1;
  std::vector<int> finger_joints_;
  Vec3 approach_local_{0, 0, 1}, finger_local_{0, 1, 0};
  double start_finger_heading_ = 0;

  // Skill state.
  std::vector<double> noise_ = std::vector<double>(6, 0.0);
  int pause_left_ = 0;
  bool planned_miss_ = false;
  Pose retry_anchor_;
  Pose hold_pose_;
  double grasp_object_z_ = 0, grasp_site_z_ = 0;
};

}  // namespace qwm::envs::experts
