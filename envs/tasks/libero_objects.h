#pragma once
// The objects of the pixel (LIBERO) scenes, built from primitives (docs/envs.md "Pixel tasks").
// Each returns the MJCF of one body for <worldbody>, at the origin (move it with with_position).
// Frames: the body origin sits on the surface it rests on (z = 0 at the bottom), so a placement
// only needs the table-top height.
//
// Resting contacts avoid MuJoCo 2.2's box-on-box collider, which returns phantom deep contacts
// for some yaws (see table_xml): bowls stand on a ring of capsules, the caddy's floor is capsule
// slats, and everything else that rests on a box rests on the table plane instead.
#include <array>
#include <string>

namespace qwm::envs::tasks {

using Rgba = std::array<double, 4>;

// The body XML of one of the builders below, placed at (x, y, z) instead of the origin.
std::string with_position(const std::string& body_xml, double x, double y, double z);

// An open bowl, outer radius 0.05 m, 0.04 m tall: a foot ring of 8 capsules, a wall of 16
// vertical capsules ("<name>_wall_<k>", k = 0..15 at angle k * 2 pi / 16 in the body frame)
// and visual panels. Free joint "<name>_joint".
std::string bowl_xml(const std::string& name, const Rgba& rgba);
inline constexpr double kBowlWallRadius = 0.046;  // centre line of the wall capsules
inline constexpr double kBowlHeight = 0.04;
inline constexpr int kBowlWallCapsules = 16;

// A cabinet of three drawers facing -x (toward the robot), 0.20 deep, 0.26 wide, 0.24 tall. The
// top drawer is the body "<name>_top_drawer" on the slide joint "<name>_top_drawer_joint"
// (position = how far it is pulled out, 0 = shut, up to kDrawerTravel); the other two are fixed.
// Static: the task moves it by editing body_pos. Contacts between cabinet and drawer are
// excluded (see cabinet_contact_xml), so the drawer slides freely inside.
std::string cabinet_xml(const std::string& name, const Rgba& rgba);
std::string cabinet_contact_xml(const std::string& name);
inline constexpr double kDrawerTravel = 0.16;
inline constexpr double kDrawerFloorZ = 0.165;  // drawer body origin above the table (cabinet frame)
// The drawer's inside, in the drawer body frame (x toward the back of the cabinet). Inside boxes
// start at z = 0: an object's origin is its bottom, so one resting on the floor counts.
inline constexpr std::array<double, 3> kDrawerInsideLow = {-0.085, -0.105, 0.0};
inline constexpr std::array<double, 3> kDrawerInsideHigh = {0.082, 0.105, 0.08};
inline constexpr double kDrawerWallTop = 0.048;  // drawer frame
inline constexpr double kDrawerFrontX = -0.102;  // outer face of the drawer front (drawer frame)
inline constexpr double kDrawerHandleZ = 0.04;   // handle height (drawer frame)

// A flat wooden tray, 0.24 x 0.32 with a 0.025 m rim. Free joint.
std::string tray_xml(const std::string& name);
inline constexpr std::array<double, 3> kTrayInsideLow = {-0.11, -0.15, 0.0};
inline constexpr std::array<double, 3> kTrayInsideHigh = {0.11, 0.15, 0.10};

// A desk caddy of two compartments side by side along y: "left" is +y in the caddy frame (the
// robot's left when the caddy is not turned). Free joint.
std::string caddy_xml(const std::string& name);
inline constexpr std::array<double, 3> kCaddyLeftLow = {-0.052, 0.004, 0.0};
inline constexpr std::array<double, 3> kCaddyLeftHigh = {0.052, 0.142, 0.10};

// A book lying flat: 0.11 long (x), 0.06 wide (y), 0.032 thick. Free joint.
std::string book_xml(const std::string& name, const Rgba& rgba);
inline constexpr std::array<double, 3> kBookHalf = {0.055, 0.03, 0.016};

// Free-standing props (distractors): a box, an upright cylinder, a plate, a mug.
std::string box_prop_xml(const std::string& name, const std::array<double, 3>& half, const Rgba& rgba);
std::string bottle_prop_xml(const std::string& name, double radius, double half_height, const Rgba& rgba);
std::string plate_xml(const std::string& name);
std::string mug_xml(const std::string& name, const Rgba& rgba);

}  // namespace qwm::envs::tasks
