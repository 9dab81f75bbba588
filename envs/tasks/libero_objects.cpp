#include "envs/tasks/libero_objects.h"

#include "envs/tasks/task_common.h"

#include <fmt/format.h>

#include <cmath>
#include <stdexcept>

namespace qwm::envs::tasks {
namespace {

std::string rgba_string(const Rgba& c) { return fmt::format("{} {} {} {}", c[0], c[1], c[2], c[3]); }

std::string box(const std::string& name_attr, std::array<double, 3> pos, std::array<double, 3> half,
                const std::string& rgba, bool visual = false) {
  return fmt::format(R"(      <geom {}{}type="box" pos="{} {} {}" size="{} {} {}" rgba="{}"/>
)",
                     visual ? "class=\"visual\" " : "", name_attr, pos[0], pos[1], pos[2], half[0],
                     half[1], half[2], rgba);
}

std::string capsule(const std::string& name_attr, std::array<double, 3> from, std::array<double, 3> to,
                    double radius, const std::string& rgba) {
  return fmt::format(R"(      <geom {}type="capsule" fromto="{} {} {} {} {} {}" size="{}" rgba="{}"/>
)",
                     name_attr, from[0], from[1], from[2], to[0], to[1], to[2], radius, rgba);
}

std::string free_body(const std::string& name, const std::string& geoms, const std::string& inertial = "") {
  return fmt::format(R"(    <body name="{0}" pos="0 0 0">
      <freejoint name="{0}_joint"/>
{1}{2}    </body>
)",
                     name, inertial, geoms);
}

constexpr const char* kAtOrigin = R"( pos="0 0 0">)";

}  // namespace

std::string with_position(const std::string& body_xml, double x, double y, double z) {
  std::string out = body_xml;
  const auto at = out.find(kAtOrigin);
  if (at == std::string::npos) throw std::logic_error("with_position: the body is not at the origin");
  out.replace(at, std::string(kAtOrigin).size(), fmt::format(R"( pos="{} {} {}">)", x, y, z));
  return out;
}

std::string bowl_xml(const std::string& name, const Rgba& rgba) {
  const std::string colour = rgba_string(rgba);
  std::string geoms;
  constexpr double kFootRadius = 0.028, kCapsule = 0.004;
  for (int k = 0; k < 8; ++k) {  // the foot ring: it stands on capsules, never box-on-box
    const double a0 = k * 2 * kPi / 8, a1 = (k + 1) * 2 * kPi / 8;
    geoms += capsule("", {kFootRadius * std::cos(a0), kFootRadius * std::sin(a0), kCapsule},
                     {kFootRadius * std::cos(a1), kFootRadius * std::sin(a1), kCapsule}, kCapsule, colour);
  }
  for (int k = 0; k < kBowlWallCapsules; ++k) {
    const double a = k * 2 * kPi / kBowlWallCapsules;
    const double x = kBowlWallRadius * std::cos(a), y = kBowlWallRadius * std::sin(a);
    geoms += capsule(fmt::format("name=\"{}_wall_{}\" ", name, k), {x, y, 0.01}, {x, y, kBowlHeight - kCapsule},
                     kCapsule, colour);
    // The visible wall: panels between the capsules, leaning out a little as a bowl's do.
    geoms += fmt::format(
        R"(      <geom class="visual" type="box" pos="{} {} {}" size="0.0035 0.0095 {}" euler="0 0 {}" rgba="{}"/>
)",
        x, y, kBowlHeight / 2 + 0.002, kBowlHeight / 2 - 0.004, a, colour);
  }
  geoms += fmt::format(R"(      <geom class="visual" type="cylinder" pos="0 0 0.008" size="{} 0.003" rgba="{}"/>
)",
                       kBowlWallRadius, colour);
  return free_body(name, geoms, R"(      <inertial pos="0 0 0.015" mass="0.12" diaginertia="1.2e-4 1.2e-4 2e-4"/>
)");
}

std::string cabinet_xml(const std::string& name, const Rgba& rgba) {
  const std::string c = rgba_string(rgba);
  const std::string handle = "0.75 0.75 0.78 1";
  std::string geoms;
  geoms += box("", {0, 0.125, 0.12}, {0.10, 0.005, 0.12}, c);    // sides
  geoms += box("", {0, -0.125, 0.12}, {0.10, 0.005, 0.12}, c);
  geoms += box("", {0.095, 0, 0.12}, {0.005, 0.12, 0.12}, c);    // back
  geoms += box("", {0, 0, 0.235}, {0.10, 0.13, 0.005}, c);       // lid
  geoms += box("", {0, 0, 0.08}, {0.095, 0.12, 0.005}, c);       // shelves
  geoms += box("", {0, 0, 0.16}, {0.095, 0.12, 0.005}, c);
  for (double z : {0.04, 0.12}) {  // the two fixed drawers: fronts and handles
    geoms += box("", {-0.1, 0, z}, {0.006, 0.118, 0.037}, c);
    geoms += capsule("", {-0.122, -0.04, z}, {-0.122, 0.04, z}, 0.007, handle);
  }
  std::string drawer;
  drawer += box(fmt::format("name=\"{}_drawer_floor\" ", name), {0, 0, 0.004}, {0.09, 0.105, 0.004}, c);
  drawer += box("", {0, 0.109, 0.026}, {0.09, 0.004, 0.022}, c);
  drawer += box("", {0, -0.109, 0.026}, {0.09, 0.004, 0.022}, c);
  drawer += box("", {0.086, 0, 0.026}, {0.004, 0.105, 0.022}, c);
  drawer += box(fmt::format("name=\"{}_drawer_front\" ", name), {-0.096, 0, 0.035}, {0.006, 0.118, 0.035}, c);
  drawer += capsule(fmt::format("name=\"{}_drawer_handle\" ", name), {-0.124, -0.045, kDrawerHandleZ},
                    {-0.124, 0.045, kDrawerHandleZ}, 0.008, handle);
  drawer += box("", {-0.11, -0.04, kDrawerHandleZ}, {0.012, 0.005, 0.005}, handle);
  drawer += box("", {-0.11, 0.04, kDrawerHandleZ}, {0.012, 0.005, 0.005}, handle);
  return fmt::format(R"(    <body name="{0}" pos="0 0 0">
{1}      <body name="{0}_top_drawer" pos="0 0 {2}">
        <joint name="{0}_top_drawer_joint" type="slide" axis="-1 0 0" range="0 {3}" damping="8" frictionloss="0.3" armature="0.5"/>
        <inertial pos="0 0 0.03" mass="0.6" diaginertia="3e-3 3e-3 4e-3"/>
{4}      </body>
    </body>
)",
                     name, geoms, kDrawerFloorZ, kDrawerTravel, drawer);
}

std::string cabinet_contact_xml(const std::string& name) {
  return fmt::format(R"(    <exclude body1="{0}" body2="{0}_top_drawer"/>
)",
                     name);
}

std::string tray_xml(const std::string& name) {
  const std::string wood = "0.62 0.45 0.27 1";
  std::string geoms;
  geoms += box(fmt::format("name=\"{}_floor\" ", name), {0, 0, 0.006}, {0.12, 0.16, 0.006}, wood);
  geoms += box("", {0.116, 0, 0.018}, {0.004, 0.16, 0.013}, wood);
  geoms += box("", {-0.116, 0, 0.018}, {0.004, 0.16, 0.013}, wood);
  geoms += box("", {0, 0.156, 0.018}, {0.12, 0.004, 0.013}, wood);
  geoms += box("", {0, -0.156, 0.018}, {0.12, 0.004, 0.013}, wood);
  return free_body(name, geoms, R"(      <inertial pos="0 0 0.008" mass="0.8" diaginertia="8e-3 5e-3 1.3e-2"/>
)");
}

std::string caddy_xml(const std::string& name) {
  const std::string colour = "0.55 0.55 0.6 1";
  std::string geoms;
  for (double y0 : {-0.073, 0.073}) {  // capsule slats under each compartment
    for (double x : {-0.039, -0.013, 0.013, 0.039}) {
      geoms += capsule("", {x, y0 - 0.065, 0.004}, {x, y0 + 0.065, 0.004}, 0.004, colour);
    }
  }
  geoms += box("", {0, 0, 0.004}, {0.06, 0.15, 0.0035}, colour, true);
  geoms += box("", {0.056, 0, 0.034}, {0.004, 0.15, 0.03}, colour);
  geoms += box("", {-0.056, 0, 0.034}, {0.004, 0.15, 0.03}, colour);
  geoms += box("", {0, 0.146, 0.034}, {0.06, 0.004, 0.03}, colour);
  geoms += box("", {0, -0.146, 0.034}, {0.06, 0.004, 0.03}, colour);
  geoms += box(fmt::format("name=\"{}_divider\" ", name), {0, 0, 0.034}, {0.052, 0.004, 0.03}, colour);
  return free_body(name, geoms, R"(      <inertial pos="0 0 0.02" mass="0.5" diaginertia="4e-3 1e-3 4e-3"/>
)");
}

std::string book_xml(const std::string& name, const Rgba& rgba) {
  const auto& h = kBookHalf;
  std::string geoms = fmt::format(
      R"(      <geom name="{}_cover" type="box" pos="0 0 {}" size="{} {} {}" density="400" friction="1.2 0.005 0.0001" rgba="{}"/>
      <geom class="visual" type="box" pos="0.004 0 {}" size="{} {} {}" rgba="0.93 0.92 0.85 1"/>
)",
      name, h[2], h[0], h[1], h[2], rgba_string(rgba), h[2], h[0] - 0.002, h[1] + 0.0005, h[2] - 0.003);
  return free_body(name, geoms);
}

std::string box_prop_xml(const std::string& name, const std::array<double, 3>& half, const Rgba& rgba) {
  return free_body(name, fmt::format(R"(      <geom type="box" pos="0 0 {}" size="{} {} {}" density="300" rgba="{}"/>
)",
                                     half[2], half[0], half[1], half[2], rgba_string(rgba)));
}

std::string bottle_prop_xml(const std::string& name, double radius, double half_height, const Rgba& rgba) {
  return free_body(name, fmt::format(
                             R"(      <geom type="cylinder" pos="0 0 {0}" size="{1} {0}" density="400" rgba="{2}"/>
      <geom class="visual" type="cylinder" pos="0 0 {3}" size="{4} {5}" rgba="{2}"/>
)",
                             half_height, radius, rgba_string(rgba), 2 * half_height + 0.02, radius * 0.4, 0.02));
}

std::string plate_xml(const std::string& name) {
  return free_body(name, R"(      <geom type="cylinder" pos="0 0 0.006" size="0.075 0.006" density="500" rgba="0.95 0.95 0.95 1"/>
)");
}

std::string mug_xml(const std::string& name, const Rgba& rgba) {
  return free_body(name, fmt::format(R"(      <geom type="cylinder" pos="0 0 0.045" size="0.035 0.045" density="300" rgba="{0}"/>
      <geom class="visual" type="box" pos="0.045 0 0.045" size="0.01 0.006 0.025" rgba="{0}"/>
)",
                                     rgba_string(rgba)));
}

}  // namespace qwm::envs::tasks
