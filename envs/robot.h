#pragma once
// The Panda-like arm and its two-finger gripper as MJCF (docs/envs.md "Common physics and
// robot"), and the scene wrapper every task uses. The MJCF is generated here, in one place,
// so the binary needs no asset files.
#include <array>
#include <string>

namespace qwm::envs {

struct RobotLayout {
  static constexpr int kArmJoints = 7;
  static constexpr std::array<double, kArmJoints> kHomePose = {
      0.0, 3.14159265358979323846 / 16, 0.0, -3.14159265358979323846 / 2 - 3.14159265358979323846 / 3,
      0.0, 3.14159265358979323846 - 0.2, 3.14159265358979323846 / 4};
  static constexpr std::array<double, kArmJoints> kTorqueLimit = {80, 80, 80, 80, 80, 12, 12};
  static constexpr double kFingerOpen = 0.04;       // finger travel (m)
  static constexpr double kFingerInitial = 0.020833;  // robosuite's initial finger opening
  static constexpr double kJointNoise = 0.02;       // reset noise std (rad)
};

// Names in the generated model.
inline constexpr const char* kArmJointNames[RobotLayout::kArmJoints] = {
    "robot0_joint1", "robot0_joint2", "robot0_joint3", "robot0_joint4",
    "robot0_joint5", "robot0_joint6", "robot0_joint7"};
inline constexpr const char* kArmMotorNames[RobotLayout::kArmJoints] = {
    "robot0_torq_j1", "robot0_torq_j2", "robot0_torq_j3", "robot0_torq_j4",
    "robot0_torq_j5", "robot0_torq_j6", "robot0_torq_j7"};
inline constexpr const char* kFingerJointNames[2] = {"gripper0_finger_joint1", "gripper0_finger_joint2"};
inline constexpr const char* kFingerActuatorNames[2] = {"gripper0_finger1", "gripper0_finger2"};
inline constexpr const char* kHandBody = "robot0_right_hand";
inline constexpr const char* kGripSite = "gripper0_grip_site";
inline constexpr const char* kFingerBodies[2] = {"gripper0_leftfinger", "gripper0_rightfinger"};

// The whole scene: common options, floor, lights, the agentview camera, the robot with its
// base at `base_pos`, then the task's own <asset> and <worldbody> content, and top-level sections
// of its own (e.g. <contact>) after the actuators. `agentview_camera` replaces the default
// agentview <camera> element (robosuite's) when not empty.
std::string scene_xml(const std::string& model_name, const std::array<double, 3>& base_pos,
                      const std::string& task_assets, const std::string& task_worldbody,
                      const std::string& task_sections = "", const std::string& agentview_camera = "");

}  // namespace qwm::envs
