#include "envs/osc_controller.h"

#include "envs/mujoco_util.h"
#include "envs/robot.h"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>

namespace qwm::envs {
namespace {

using Mat3 = Eigen::Matrix3d;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Mat7 = Eigen::Matrix<double, 7, 7>;
using Mat67 = Eigen::Matrix<double, 6, 7>;
using Vec7 = Eigen::Matrix<double, 7, 1>;
using RowMat3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;

// Pseudo-inverse of a symmetric positive semi-definite matrix: eigenvalues (= singular values)
// below `threshold` are dropped, as numpy's pinv with an absolute cutoff would.
template <int N>
Eigen::Matrix<double, N, N> symmetric_pinv(const Eigen::Matrix<double, N, N>& a, double threshold) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, N, N>> solver(a);
  Eigen::Matrix<double, N, 1> inverse_values;
  for (int i = 0; i < N; ++i) {
    double value = solver.eigenvalues()(i);
    inverse_values(i) = std::abs(value) < threshold ? 0.0 : 1.0 / value;
  }
  return solver.eigenvectors() * inverse_values.asDiagonal() * solver.eigenvectors().transpose();
}

Eigen::Vector3d axis_angle(const Mat3& rotation) {
  Eigen::AngleAxisd aa(rotation);
  return aa.axis() * aa.angle();
}

}  // namespace

void OscController::bind(const mjModel* model, const OscGains& gains) {
  model_ = model;
  gains_ = gains;
  grip_site_ = require_id(model, mjOBJ_SITE, kGripSite);
  for (int i = 0; i < 7; ++i) {
    int joint = require_id(model, mjOBJ_JOINT, kArmJointNames[i]);
    dof_[i] = model->jnt_dofadr[joint];
    qpos_adr_[i] = model->jnt_qposadr[joint];
    motor_[i] = require_id(model, mjOBJ_ACTUATOR, kArmMotorNames[i]);
    torque_low_[i] = model->actuator_ctrlrange[2 * motor_[i]];
    torque_high_[i] = model->actuator_ctrlrange[2 * motor_[i] + 1];
  }
  full_mass_.assign(static_cast<size_t>(model->nv) * model->nv, 0.0);
  jacp_.assign(3 * static_cast<size_t>(model->nv), 0.0);
  jacr_.assign(3 * static_cast<size_t>(model->nv), 0.0);
}

void OscController::set_nullspace_pose(const mjData* data) {
  for (int i = 0; i < 7; ++i) nullspace_q0_[i] = data->qpos[qpos_adr_[i]];
}

void OscController::set_goal(const mjData* data, const double* action) {
  const double* p = data->site_xpos + 3 * grip_site_;
  for (int k = 0; k < 3; ++k) goal_pos_[k] = p[k] + gains_.output_max_pos * action[k];
  Eigen::Vector3d rotation_delta(action[3], action[4], action[5]);
  rotation_delta *= gains_.output_max_rot;
  Mat3 delta = Mat3::Identity();
  double angle = rotation_delta.norm();
  if (angle > 1e-12) delta = Eigen::AngleAxisd(angle, rotation_delta / angle).toRotationMatrix();
  Mat3 current = Eigen::Map<const RowMat3>(data->site_xmat + 9 * grip_site_);
  RowMat3 goal = delta * current;
  std::copy(goal.data(), goal.data() + 9, goal_rot_.begin());
}

void OscController::apply_torques(mjData* data) {
  const mjModel* m = model_;
  const int nv = m->nv;
  mj_fullM(m, full_mass_.data(), data->qM);
  mj_jacSite(m, data, jacp_.data(), jacr_.data(), grip_site_);

  Mat7 mass;
  Mat67 jac;
  Vec7 q, qdot, bias;
  for (int i = 0; i < 7; ++i) {
    for (int j = 0; j < 7; ++j) mass(i, j) = full_mass_[static_cast<size_t>(dof_[i]) * nv + dof_[j]];
    for (int r = 0; r < 3; ++r) {
      jac(r, i) = jacp_[static_cast<size_t>(r) * nv + dof_[i]];
      jac(r + 3, i) = jacr_[static_cast<size_t>(r) * nv + dof_[i]];
    }
    q(i) = data->qpos[qpos_adr_[i]];
    qdot(i) = data->qvel[dof_[i]];
    bias(i) = data->qfrc_bias[dof_[i]];
  }
  const Mat7 mass_inv = mass.llt().solve(Mat7::Identity());

  const double kp = gains_.kp;
  const double kv = 2 * std::sqrt(kp) * gains_.damping_ratio;
  Eigen::Map<const Eigen::Vector3d> pos(data->site_xpos + 3 * grip_site_);
  Mat3 rot = Eigen::Map<const RowMat3>(data->site_xmat + 9 * grip_site_);
  Mat3 goal_rot = Eigen::Map<const RowMat3>(goal_rot_.data());
  Eigen::Map<const Eigen::Vector3d> goal_pos(goal_pos_.data());
  Eigen::Matrix<double, 6, 1> twist = jac * qdot;

  Eigen::Vector3d force = kp * (goal_pos - pos) - kv * twist.head<3>();
  Eigen::Vector3d moment = kp * axis_angle(goal_rot * rot.transpose()) - kv * twist.tail<3>();

  const Mat6 lambda_inv = jac * mass_inv * jac.transpose();
  const double cutoff = gains_.pinv_threshold;
  const Mat6 lambda = symmetric_pinv<6>(lambda_inv, cutoff);
  const Mat3 lambda_pos = symmetric_pinv<3>(Mat3(lambda_inv.topLeftCorner<3, 3>()), cutoff);
  const Mat3 lambda_ori = symmetric_pinv<3>(Mat3(lambda_inv.bottomRightCorner<3, 3>()), cutoff);

  Eigen::Matrix<double, 6, 1> wrench;
  wrench.head<3>() = lambda_pos * force;
  wrench.tail<3>() = lambda_ori * moment;
  Vec7 tau = jac.transpose() * wrench + bias;

  // Nullspace: pull towards the reset pose without disturbing the task-space motion.
  const double null_kp = gains_.nullspace_kp;
  const double null_kv = 2 * std::sqrt(null_kp);
  Eigen::Map<const Vec7> q0(nullspace_q0_.data());
  const Eigen::Matrix<double, 7, 6> jac_bar = mass_inv * jac.transpose() * lambda;
  const Mat7 nullspace = Mat7::Identity() - jac_bar * jac;
  tau += nullspace.transpose() * (mass * (null_kp * (q0 - q) - null_kv * qdot));

  for (int i = 0; i < 7; ++i) {
    unclipped_[i] = tau(i);
    data->ctrl[motor_[i]] = std::clamp(tau(i), torque_low_[i], torque_high_[i]);
  }
}

void GripperStateMachine::bind(const mjModel* model) {
  for (int i = 0; i < 2; ++i) {
    actuator_[i] = require_id(model, mjOBJ_ACTUATOR, kFingerActuatorNames[i]);
    ctrl_low_[i] = model->actuator_ctrlrange[2 * actuator_[i]];
    ctrl_high_[i] = model->actuator_ctrlrange[2 * actuator_[i] + 1];
  }
}

void GripperStateMachine::substep(mjData* data, double action) {
  const double sign = action > 0 ? 1.0 : (action < 0 ? -1.0 : 0.0);
  state_ = std::clamp(state_ + 0.01 * sign, -1.0, 1.0);
  // Finger 1 closes towards its lower limit (0), finger 2 towards its upper limit (0).
  const double closed_fraction = 0.5 * (state_ + 1);  // 0 open .. 1 closed
  data->ctrl[actuator_[0]] = ctrl_high_[0] + closed_fraction * (ctrl_low_[0] - ctrl_high_[0]);
  data->ctrl[actuator_[1]] = ctrl_low_[1] + closed_fraction * (ctrl_high_[1] - ctrl_low_[1]);
}

}  // namespace qwm::envs
