#pragma once
// OSC_POSE: operational-space control of the grip site (docs/envs.md), plus
// the robosuite-style gripper state machine. One controller per mjData; no allocation after
// bind(), so the per-substep cost is the linear algebra alone.
#include <mujoco/mujoco.h>

#include <array>
#include <vector>

namespace qwm::envs {

struct OscGains {
  double kp = 150;                 // position and orientation stiffness
  double damping_ratio = 1;        // kv = 2 sqrt(kp) * damping_ratio
  double nullspace_kp = 10;        // pull towards the reset pose
  double output_max_pos = 0.05;    // m per action at |a| = 1
  double output_max_rot = 0.5;     // rad per action at |a| = 1
  double pinv_threshold = 2.5e-4;  // singular values below this are dropped
};

class OscController {
 public:
  // Looks up the arm joints, motors and the grip site by their names in robot.h.
  void bind(const mjModel* model, const OscGains& gains = {});

  // Reset pose for the nullspace term (the arm's joint angles after reset).
  void set_nullspace_pose(const mjData* data);
  const std::array<double, 7>& nullspace_pose() const { return nullspace_q0_; }
  void restore_nullspace_pose(const std::array<double, 7>& q0) { nullspace_q0_ = q0; }
  // Once per action: goal_pos = p + 0.05 a[0:3], goal_R = exp(0.5 a[3:6]) R. Needs current
  // kinematics in `data` (after mj_forward or mj_step1). `action` is already in [-1, 1].
  void set_goal(const mjData* data, const double* action);
  // Every substep (after mj_step1): arm torques into data->ctrl, clipped to the motor range.
  void apply_torques(mjData* data);

  const std::array<double, 3>& goal_pos() const { return goal_pos_; }
  const std::array<double, 9>& goal_rot() const { return goal_rot_; }  // row-major
  // The torques applied in the last apply_torques, before and after clipping.
  const std::array<double, 7>& last_unclipped_torques() const { return unclipped_; }

 private:
  const mjModel* model_ = nullptr;
  OscGains gains_;
  int grip_site_ = -1;
  std::array<int, 7> dof_{};      // dof index of each arm joint
  std::array<int, 7> qpos_adr_{};
  std::array<int, 7> motor_{};
  std::array<double, 7> torque_low_{}, torque_high_{};
  std::array<double, 7> nullspace_q0_{};
  std::array<double, 3> goal_pos_{};
  std::array<double, 9> goal_rot_{};
  std::array<double, 7> unclipped_{};
  std::vector<double> full_mass_, jacp_, jacr_;
};

// Gripper: +1 closes, -1 opens. Per substep the state moves 0.01 * sign(action) within
// [-1, 1]; state +1 = both fingers at 0 (closed), -1 = fully open.
class GripperStateMachine {
 public:
  void bind(const mjModel* model);
  void reset(double state = 0) { state_ = state; }
  void substep(mjData* data, double action);
  double state() const { return state_; }

 private:
  double state_ = 0;
  std::array<int, 2> actuator_{};
  std::array<double, 2> ctrl_low_{}, ctrl_high_{};
};

}  // namespace qwm::envs
