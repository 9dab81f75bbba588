#include "envs/tasks/libero_task.h"

#include "envs/tasks/libero_language.h"
#include "envs/tasks/task_common.h"

#include <fmt/format.h>

#include <cmath>

namespace qwm::envs::tasks {

std::string libero_table_xml(const std::string& rgba) { return table_xml(kLiberoTableTop, 0.4, 0.5, 0.025, rgba); }

LiberoTask::LiberoTask(std::string name, const std::string& xml, std::string instruction,
                       const EnvOptions& options)
    : TaskEnv(std::move(name), xml, kLiberoHorizon, options),
      instruction_(std::move(instruction)),
      tokens_(tokenize_instruction(instruction_)) {}

Observation LiberoTask::observe() {
  Observation obs = TaskEnv::observe();
  obs.instruction_tokens = tokens_;
  return obs;
}

std::vector<std::pair<std::string, int>> LiberoTask::low_dim_layout() const {
  return {{"ee_pos", 3}, {"ee_ori", 3}, {"ee_states", 6}, {"gripper_states", 2}, {"joint_states", 7}};
}

void LiberoTask::flat_observation(double* out) const {
  std::copy(grip_pos(), grip_pos() + 3, out);
  // Axis-angle of the hand quaternion, as LIBERO's quat2axisangle (w >= 0 taken).
  const double* q = hand_quat();
  const double sign = q[0] < 0 ? -1.0 : 1.0;
  const double w = std::min(1.0, sign * q[0]);
  const double angle = 2 * std::acos(w);
  const double s = std::sqrt(std::max(0.0, 1 - w * w));
  for (int k = 0; k < 3; ++k) out[3 + k] = s < 1e-9 ? 0.0 : sign * q[1 + k] / s * angle;
  std::copy(out, out + 6, out + 6);  // ee_states = ee_pos, ee_ori
  out[12] = finger_qpos(0);
  out[13] = finger_qpos(1);
  for (int j = 0; j < 7; ++j) out[14 + j] = arm_qpos(j);
}

std::string LiberoTask::image_key(const std::string& camera) const {
  if (camera == "robot0_eye_in_hand") return "eye_in_hand_rgb";
  return camera + "_rgb";
}

bool LiberoTask::inside(int object_body, const Container& container) const {
  const double* p = data()->xpos + 3 * object_body;
  const double* origin = data()->xpos + 3 * container.body;
  const double* R = data()->xmat + 9 * container.body;  // row-major: local = R^T (p - origin)
  double d[3] = {p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]};
  for (int k = 0; k < 3; ++k) {
    const double local = R[k] * d[0] + R[3 + k] * d[1] + R[6 + k] * d[2];
    if (local < container.low[k] || local > container.high[k]) return false;
  }
  return true;
}

bool LiberoTask::in(int object_body, const Container& container) const {
  return bodies_touch(object_body, container.body) && inside(object_body, container);
}

std::array<double, 2> LiberoTask::place_in(std::mt19937_64& rng, const Region& r, bool randomize) {
  if (!randomize) return {(r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2};
  return {uniform(rng, r.x0, r.x1), uniform(rng, r.y0, r.y1)};
}

void LiberoTask::rest_on_table(const FreeBody& body, const std::array<double, 2>& xy, double yaw) {
  set_free_pose(body, {xy[0], xy[1], kLiberoTableTop + 0.0005}, yaw_quat(yaw));
}

double LiberoTask::qpos_of(int joint) const { return data()->qpos[model()->jnt_qposadr[joint]]; }

void LiberoTask::set_qpos_of(int joint, double value) { data()->qpos[model()->jnt_qposadr[joint]] = value; }

}  // namespace qwm::envs::tasks
