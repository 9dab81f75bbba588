#include "envs/robot.h"

#include <fmt/format.h>

namespace qwm::envs {
namespace {

// Arm: Panda kinematics (docs/envs.md). Each body: offset and rotation from its parent, a capsule
// along the link to the next joint, explicit mass (inertia from a 7 cm radius of gyration).
constexpr const char* kArmXml = R"(
    <body name="robot0_link0" pos="{bx} {by} {bz}">
      <inertial pos="0 0 0.05" mass="4" diaginertia="0.02 0.02 0.02"/>
      <geom class="robot_visual" type="cylinder" pos="0 0 -{half_pedestal}" size="0.09 {half_pedestal}" rgba="0.2 0.2 0.2 1"/>
      <geom class="robot_link" type="capsule" fromto="0 0 0 0 0 0.25" size="0.06"/>
      <body name="robot0_link1" pos="0 0 0.333">
        <inertial pos="0 0 -0.07" mass="3" diaginertia="0.015 0.015 0.01"/>
        <joint name="robot0_joint1" range="-2.8973 2.8973" damping="0.1"/>
        <geom class="robot_link" type="sphere" size="0.06"/>
        <body name="robot0_link2" quat="0.70710678 -0.70710678 0 0">
          <inertial pos="0 -0.07 0" mass="3" diaginertia="0.015 0.01 0.015"/>
          <joint name="robot0_joint2" range="-1.7628 1.7628" damping="0.1"/>
          <geom class="robot_link" type="capsule" fromto="0 0 0 0 -0.25 0" size="0.06"/>
          <body name="robot0_link3" pos="0 -0.316 0" quat="0.70710678 0.70710678 0 0">
            <inertial pos="0.04 0 -0.03" mass="2" diaginertia="0.01 0.01 0.008"/>
            <joint name="robot0_joint3" range="-2.8973 2.8973" damping="0.1"/>
            <geom class="robot_link" type="capsule" fromto="0 0 -0.06 0.0825 0 0" size="0.055"/>
            <body name="robot0_link4" pos="0.0825 0 0" quat="0.70710678 0.70710678 0 0">
              <inertial pos="-0.04 0.07 0" mass="2" diaginertia="0.01 0.008 0.01"/>
              <joint name="robot0_joint4" range="-3.0718 -0.0698" damping="0.1"/>
              <geom class="robot_link" type="capsule" fromto="0 0 0 -0.0825 0.3 0" size="0.055"/>
              <body name="robot0_link5" pos="-0.0825 0.384 0" quat="0.70710678 -0.70710678 0 0">
                <inertial pos="0 0.03 -0.1" mass="2" diaginertia="0.01 0.01 0.005"/>
                <joint name="robot0_joint5" range="-2.8973 2.8973" damping="0.1"/>
                <geom class="robot_link" type="capsule" fromto="0 0 -0.2 0 0 0" size="0.05"/>
                <body name="robot0_link6" quat="0.70710678 0.70710678 0 0">
                  <inertial pos="0.04 0 0" mass="1.5" diaginertia="0.005 0.005 0.005"/>
                  <joint name="robot0_joint6" range="-0.0175 3.7525" damping="0.01"/>
                  <geom class="robot_link" type="capsule" fromto="0 0 0 0.088 0 0" size="0.05"/>
                  <body name="robot0_link7" pos="0.088 0 0" quat="0.70710678 0.70710678 0 0">
                    <inertial pos="0 0 0.05" mass="0.5" diaginertia="0.002 0.002 0.002"/>
                    <joint name="robot0_joint7" range="-2.8973 2.8973" damping="0.01"/>
                    <geom class="robot_link" type="cylinder" pos="0 0 0.07" size="0.045 0.035"/>
                    <body name="robot0_right_hand" pos="0 0 0.107" quat="0.92387953 0 0 -0.38268343">
                      <inertial pos="0 0 0.04" mass="0.5" diaginertia="0.002 0.0005 0.002"/>
                      <camera name="robot0_eye_in_hand" pos="0.05 0 0" quat="0 0.70710678 0.70710678 0" fovy="75"/>
                      <geom class="robot_link" type="box" pos="0 0 0.03" size="0.03 0.09 0.025" rgba="0.9 0.9 0.9 1"/>
                      <site name="gripper0_grip_site" pos="0 0 0.097" size="0.006" rgba="1 0 0 0.5" group="1"/>
                      <body name="gripper0_leftfinger" pos="0 0 0.0584">
                        <inertial pos="0 0.012 0.025" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                        <joint name="gripper0_finger_joint1" class="finger" range="0 0.04"/>
                        <geom class="robot_link" type="box" pos="0 0.014 0.02" size="0.01 0.006 0.02" rgba="0.9 0.9 0.9 1"/>
                        <geom name="gripper0_finger1_pad" class="finger_pad" pos="0 0.004 0.0386"/>
                      </body>
                      <body name="gripper0_rightfinger" pos="0 0 0.0584">
                        <inertial pos="0 -0.012 0.025" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>
                        <joint name="gripper0_finger_joint2" class="finger" range="-0.04 0"/>
                        <geom class="robot_link" type="box" pos="0 -0.014 0.02" size="0.01 0.006 0.02" rgba="0.9 0.9 0.9 1"/>
                        <geom name="gripper0_finger2_pad" class="finger_pad" pos="0 -0.004 0.0386"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
)";

constexpr const char* kAgentviewCamera =
    R"(<camera name="agentview" pos="0.5 0 1.35" quat="0.653 0.271 0.271 0.653" fovy="45"/>)";

constexpr const char* kSceneXml = R"(<mujoco model="{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" impratio="20" cone="elliptic" integrator="Euler"/>
  <size njmax="1000" nconmax="300" nstack="1000000"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="1024" offheight="1024"/>
  </visual>
  <default>
    <joint axis="0 0 1"/>
    <geom contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001"/>
    <default class="robot_link">
      <geom contype="2" conaffinity="1" rgba="0.95 0.95 0.95 1"/>
    </default>
    <default class="robot_visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
    <default class="finger">
      <joint type="slide" axis="0 1 0" damping="100" armature="1" frictionloss="1"/>
    </default>
    <default class="finger_pad">
      <geom type="box" size="0.008 0.004 0.008" contype="2" conaffinity="1" condim="4"
            friction="2 0.05 0.0001" rgba="0.3 0.3 0.3 1"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>
  <asset>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.45 0.45 0.45" rgb2="0.55 0.55 0.55" width="256" height="256"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="6 6"/>
{task_assets}
  </asset>
  <worldbody>
    <light pos="1 1 3" dir="-0.3 -0.3 -1" directional="true" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <light pos="-1 -1 3" dir="0.3 0.3 -1" directional="true" diffuse="0.4 0.4 0.4" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor_mat"/>
    {agentview}
    <camera name="frontview" pos="1.6 0 1.45" quat="0.56 0.43 0.43 0.56" fovy="45"/>
{robot}
{task_worldbody}
  </worldbody>
  <actuator>
    <motor name="robot0_torq_j1" joint="robot0_joint1" ctrlrange="-80 80"/>
    <motor name="robot0_torq_j2" joint="robot0_joint2" ctrlrange="-80 80"/>
    <motor name="robot0_torq_j3" joint="robot0_joint3" ctrlrange="-80 80"/>
    <motor name="robot0_torq_j4" joint="robot0_joint4" ctrlrange="-80 80"/>
    <motor name="robot0_torq_j5" joint="robot0_joint5" ctrlrange="-80 80"/>
    <motor name="robot0_torq_j6" joint="robot0_joint6" ctrlrange="-12 12"/>
    <motor name="robot0_torq_j7" joint="robot0_joint7" ctrlrange="-12 12"/>
    <position name="gripper0_finger1" joint="gripper0_finger_joint1" kp="1000" ctrlrange="0 0.04" forcerange="-20 20"/>
    <position name="gripper0_finger2" joint="gripper0_finger_joint2" kp="1000" ctrlrange="-0.04 0" forcerange="-20 20"/>
  </actuator>
{task_sections}</mujoco>
)";

}  // namespace

std::string scene_xml(const std::string& model_name, const std::array<double, 3>& base_pos,
                      const std::string& task_assets, const std::string& task_worldbody,
                      const std::string& task_sections, const std::string& agentview_camera) {
  // The pedestal reaches from the floor up to the base.
  std::string robot = fmt::format(kArmXml, fmt::arg("bx", base_pos[0]), fmt::arg("by", base_pos[1]),
                                  fmt::arg("bz", base_pos[2]),
                                  fmt::arg("half_pedestal", base_pos[2] / 2));
  return fmt::format(kSceneXml, fmt::arg("name", model_name), fmt::arg("task_assets", task_assets),
                     fmt::arg("robot", robot), fmt::arg("task_worldbody", task_worldbody),
                     fmt::arg("task_sections", task_sections),
                     fmt::arg("agentview", agentview_camera.empty() ? kAgentviewCamera : agentview_camera));
}

}  // namespace qwm::envs
