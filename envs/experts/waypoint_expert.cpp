#include "envs/experts/waypoint_expert.h"

#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace qwm::envs::experts {
namespace {

constexpr double kPositionScale = 0.05;  // m per unit of translation action (docs/envs.md)
constexpr double kRotationScale = 0.5;   // rad per unit of rotation action

bool ends_with(const std::string& text, const std::string& suffix) {
  return text.size() >= suffix.size() && text.compare(text.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// Scales a 3-vector down so that no component exceeds `cap` (keeps the direction).
void cap_components(double* v, double cap) {
  const double largest = std::max({std::abs(v[0]), std::abs(v[1]), std::abs(v[2])});
  if (largest > cap && largest > 0) {
    for (int i = 0; i < 3; ++i) v[i] *= cap / largest;
  }
}

}  // namespace

std::string phase_name(Phase phase) {
  switch (phase) {
    case Phase::approach: return "approach";
    case Phase::descend: return "descend";
    case Phase::grasp: return "grasp";
    case Phase::lift: return "lift";
    case Phase::carry: return "carry";
    case Phase::align: return "align";
    case Phase::insert: return "insert";
    case Phase::release: return "release";
    case Phase::retreat: return "retreat";
    case Phase::retry: return "retry";
    case Phase::done: return "done";
  }
  return "unknown";
}

WaypointExpert::WaypointExpert(Skill skill, uint64_t seed) : skill_(std::move(skill)), rng_(seed) {
  planned_miss_ = std::bernoulli_distribution(std::clamp(skill_.missed_grasp_probability, 0.0, 1.0))(rng_);
}

void WaypointExpert::enter(Phase next) {
  phase_ = next;
  phase_steps_ = 0;
}

int WaypointExpert::settle_steps(int base) const {
  return static_cast<int>(std::lround(base * skill_.settle_steps_scale));
}

bool WaypointExpert::reached(const Waypoint& waypoint, const Gripper& gripper) const {
  return norm(sub(waypoint.target.pos, gripper.site.pos)) < waypoint.pos_tolerance &&
         rotation_angle(waypoint.target.rot, gripper.site.rot) < waypoint.rot_tolerance;
}

void WaypointExpert::locate_gripper(Env& env) {
  const mjModel* m = env.model();
  const mjData* d = env.data();
  if (!m || !d) throw std::runtime_error("scripted expert: the env has no MuJoCo model/data");
  grip_site_ = mj_name2id(m, mjOBJ_SITE, "grip_site");
  for (int i = 0; grip_site_ < 0 && i < m->nsite; ++i) {
    const char* name = mj_id2name(m, mjOBJ_SITE, i);
    if (name && ends_with(name, "grip_site")) grip_site_ = i;
  }
  if (grip_site_ < 0) throw std::runtime_error("scripted expert: the scene has no site named 'grip_site'");
  finger_joints_.clear();
  for (int j = 0; j < m->njnt; ++j) {
    const char* name = mj_id2name(m, mjOBJ_JOINT, j);
    if (m->jnt_type[j] == mjJNT_SLIDE && name && std::string(name).find("finger") != std::string::npos)
      finger_joints_.push_back(j);
  }
  if (finger_joints_.empty())
    throw std::runtime_error("scripted expert: the scene has no slide joint named '*finger*' (the gripper)");

  // Both axes are fixed in the grip-site frame: measure them once in world and carry them over.
  const Mat3 site_rot = [&] {
    Mat3 r;
    std::copy(d->site_xmat + 9 * grip_site_, d->site_xmat + 9 * grip_site_ + 9, r.begin());
    return r;
  }();
  const Vec3 site_pos{d->site_xpos[3 * grip_site_], d->site_xpos[3 * grip_site_ + 1], d->site_xpos[3 * grip_site_ + 2]};
  const int hand = m->site_bodyid[grip_site_];
  const Vec3 hand_pos{d->xpos[3 * hand], d->xpos[3 * hand + 1], d->xpos[3 * hand + 2]};
  const Vec3 site_offset = sub(site_pos, hand_pos);
  // The grip site sits beyond the hand along the approach axis; if it sits on the hand origin,
  // fall back to the site's own z axis (robosuite's convention).
  const Vec3 approach_world = norm(site_offset) > 1e-4 ? normalized(site_offset) : column(site_rot, 2);
  const int finger = finger_joints_.front();
  Vec3 finger_world{d->xaxis[3 * finger], d->xaxis[3 * finger + 1], d->xaxis[3 * finger + 2]};
  finger_world = sub(finger_world, scale(approach_world, dot(finger_world, approach_world)));
  const Mat3 to_site = transpose(site_rot);
  approach_local_ = normalized(rotate(to_site, approach_world));
  finger_local_ = normalized(rotate(to_site, finger_world));
}

Gripper WaypointExpert::read_gripper(const Observation& obs, Env& env) {
  const mjData* d = env.data();
  Gripper g;
  // Robomimic's keys for the state tasks, LIBERO's for the pixel tasks.
  const bool libero = !obs.has("robot0_eef_pos") && obs.has("ee_pos");
  const auto& eef = obs.at(libero ? "ee_pos" : "robot0_eef_pos");
  if (eef.size() != 3) throw std::invalid_argument("scripted expert: the end-effector position must have 3 values");
  g.site.pos = {eef[0], eef[1], eef[2]};
  std::copy(d->site_xmat + 9 * grip_site_, d->site_xmat + 9 * grip_site_ + 9, g.site.rot.begin());
  g.approach_axis = rotate(g.site.rot, approach_local_);
  g.finger_axis = rotate(g.site.rot, finger_local_);
  const auto& fingers = obs.at(libero ? "gripper_states" : "robot0_gripper_qpos");
  g.opening = 0;
  for (double q : fingers) g.opening += std::abs(q);
  for (double value : eef)
    if (!std::isfinite(value)) throw std::runtime_error("scripted expert: the observation holds NaN/inf");
  return g;
}

Mat3 WaypointExpert::top_down(double finger_heading) const { return tilted_down(finger_heading, 0, {1, 0, 0}); }

Mat3 WaypointExpert::tilted_down(double finger_heading, double tilt, const Vec3& outward) const {
  const Vec3 finger{std::cos(finger_heading), std::sin(finger_heading), 0};
  Vec3 lean = sub(Vec3{outward[0], outward[1], 0}, scale(finger, outward[0] * finger[0] + outward[1] * finger[1]));
  if (norm(lean) < 1e-9) lean = {-finger[1], finger[0], 0};
  const Vec3 down = add(Vec3{0, 0, -std::cos(tilt)}, scale(normalized(lean), std::sin(tilt)));
  const Mat3 desired = from_columns(finger, cross(down, finger), down);
  const Mat3 local = from_columns(finger_local_, cross(approach_local_, finger_local_), approach_local_);
  // R * local = desired  =>  R = desired * local^T.
  return mul(desired, transpose(local));
}

double WaypointExpert::nearest_finger_heading(const Gripper& gripper, double heading, double period) const {
  (void)gripper;
  // Measured from the start pose, not the current one: the wrist then never turns more than
  // period / 2 from where it began, which keeps the last joint inside its range.
  return closest_equivalent(heading, period, start_finger_heading_);
}

std::optional<Waypoint> WaypointExpert::pick(const PickPlan& plan, const Gripper& gripper) {
  Waypoint w;
  w.target = plan.grasp;
  switch (phase_) {
    case Phase::approach: {
      w.target.pos[2] += plan.approach_height;
      w.pos_tolerance = 0.012;
      w.rot_tolerance = 0.08;
      if (reached(w, gripper) || phase_steps_ > 150) enter(Phase::descend);
      return w;
    }
    case Phase::descend: {
      // A deliberate miss (mh): close well above the grasp height, notice, and retry.
      if (planned_miss_) w.target.pos[2] += 0.045;
      w.pos_tolerance = 0.006;
      w.rot_tolerance = 0.06;
      w.speed_cap = 0.6;
      w.allow_pause = false;
      if (reached(w, gripper) || phase_steps_ > 80) {
        enter(Phase::grasp);
        hold_pose_ = w.target;
        grasp_object_z_ = plan.object_z;
        grasp_site_z_ = gripper.site.pos[2];
      }
      return w;
    }
    case Phase::grasp: {
      w.target = hold_pose_;
      w.gripper = 1;
      w.allow_pause = false;
      w.allow_noise = false;
      if (phase_steps_ >= settle_steps(plan.grasp_steps)) enter(Phase::lift);
      return w;
    }
    case Phase::lift: {
      w.target = hold_pose_;
      w.target.pos[2] = grasp_site_z_ + plan.lift_height;
      w.gripper = 1;
      w.pos_tolerance = 0.015;
      const double site_rise = gripper.site.pos[2] - grasp_site_z_;
      const double object_rise = plan.object_z - grasp_object_z_;
      if (site_rise > 0.03 && object_rise < 0.5 * site_rise) {
        planned_miss_ = false;  // the deliberate miss happens once
        return retry_from(gripper);
      }
      if (reached(w, gripper) || phase_steps_ > 100) return std::nullopt;
      return w;
    }
    case Phase::retry:
      return retry_from(gripper);
    default:
      return std::nullopt;
  }
}

bool WaypointExpert::still_held(double object_z, const Gripper& gripper) const {
  // Held objects keep their height relative to the grip site (within a few cm of slip).
  return (object_z - gripper.site.pos[2]) > (grasp_object_z_ - grasp_site_z_) - 0.03 && gripper.opening > 0.002;
}

Waypoint WaypointExpert::retry_from(const Gripper& gripper) {
  if (phase_ != Phase::retry) {
    enter(Phase::retry);
    retry_anchor_ = gripper.site;
    retry_anchor_.pos[2] += 0.06;
    ++retries_;
  }
  Waypoint w;
  w.target = retry_anchor_;
  w.gripper = -1;
  w.pos_tolerance = 0.015;
  w.allow_pause = false;
  if ((reached(w, gripper) && phase_steps_ >= settle_steps(8)) || phase_steps_ > 60) enter(Phase::approach);
  return w;
}

std::vector<double> WaypointExpert::to_action(const Waypoint& waypoint, const Gripper& gripper) {
  std::vector<double> action(7, 0.0);
  action[6] = waypoint.gripper >= 0 ? 1.0 : -1.0;
  if (pause_left_ > 0) {
    --pause_left_;
    return action;  // a hesitation: zero motion holds the current pose, the gripper stays as it is
  }
  if (waypoint.allow_pause && skill_.pause_probability > 0 &&
      std::bernoulli_distribution(skill_.pause_probability)(rng_)) {
    pause_left_ = std::uniform_int_distribution<int>(skill_.pause_min_steps,
                                                     std::max(skill_.pause_min_steps, skill_.pause_max_steps))(rng_);
  }
  const Vec3 position_error = sub(waypoint.target.pos, gripper.site.pos);
  const Vec3 rotation = rotation_error(waypoint.target.rot, gripper.site.rot);
  for (int i = 0; i < 3; ++i) {
    action[i] = position_error[i] / kPositionScale;
    action[3 + i] = rotation[i] / kRotationScale;
  }
  cap_components(action.data(), std::min(1.0, skill_.speed * waypoint.speed_cap));
  cap_components(action.data() + 3, std::min(1.0, skill_.rotation_speed * waypoint.rotation_cap));
  if (skill_.action_noise > 0) {
    std::normal_distribution<double> normal(0.0, 1.0);
    const double rho = skill_.noise_correlation;
    const double innovation = std::sqrt(std::max(0.0, 1 - rho * rho)) * skill_.action_noise;
    for (int i = 0; i < 6; ++i) {
      noise_[i] = rho * noise_[i] + innovation * normal(rng_);
      // Noise is smaller on rotations and off in delicate phases (closing on an object).
      if (waypoint.allow_noise) action[i] += (i < 3 ? 1.0 : 0.5) * noise_[i];
    }
  }
  for (double& a : action) a = std::clamp(a, -1.0, 1.0);
  return action;
}

std::vector<double> WaypointExpert::act(const Observation& obs, Env& env) {
  const int step = env.steps_taken();
  if (!begun_ || (step == 0 && last_step_seen_ != 0)) {
    // A fresh episode: restart the state machine (the skill stays the same).
    locate_gripper(env);
    phase_ = Phase::approach;
    phase_steps_ = 0;
    pause_left_ = 0;
    std::fill(noise_.begin(), noise_.end(), 0.0);
    const Gripper gripper = read_gripper(obs, env);
    start_finger_heading_ = std::atan2(gripper.finger_axis[1], gripper.finger_axis[0]);
    begin(obs, env, gripper);
    begun_ = true;
  }
  last_step_seen_ = step;
  const Gripper gripper = read_gripper(obs, env);
  const Waypoint waypoint = plan(obs, env, gripper);
  ++phase_steps_;
  return to_action(waypoint, gripper);
}

}  // namespace qwm::envs::experts
