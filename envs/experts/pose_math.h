#pragma once
// Small rigid-body helpers for the scripted experts: 3-vectors, row-major rotation matrices
// (MuJoCo's xmat layout) and the world-frame axis-angle errors the OSC action interface takes.
#include <array>

namespace qwm::envs::experts {

using Vec3 = std::array<double, 3>;
using Mat3 = std::array<double, 9>;  // row-major, columns = the frame's axes in world coordinates

struct Pose {
  Vec3 pos{};
  Mat3 rot{1, 0, 0, 0, 1, 0, 0, 0, 1};
};

Vec3 add(const Vec3& a, const Vec3& b);
Vec3 sub(const Vec3& a, const Vec3& b);
Vec3 scale(const Vec3& a, double s);
double dot(const Vec3& a, const Vec3& b);
Vec3 cross(const Vec3& a, const Vec3& b);
double norm(const Vec3& a);
Vec3 normalized(const Vec3& a);  // throws std::invalid_argument on a (near) zero vector

Mat3 identity();
Mat3 mul(const Mat3& a, const Mat3& b);
Mat3 transpose(const Mat3& a);
Vec3 rotate(const Mat3& r, const Vec3& v);
Vec3 column(const Mat3& r, int axis);
Mat3 from_columns(const Vec3& x, const Vec3& y, const Vec3& z);
Mat3 rot_z(double angle);
Mat3 from_quat_wxyz(const std::array<double, 4>& q);
// The rotation whose exponential is `axis_angle` (axis * angle, radians).
Mat3 from_axis_angle(const Vec3& axis_angle);
// log(r): axis * angle with angle in [0, pi].
Vec3 axis_angle(const Mat3& r);
// The world-frame rotation that takes `current` to `target`, as axis * angle: log(target current^T).
Vec3 rotation_error(const Mat3& target, const Mat3& current);
double rotation_angle(const Mat3& target, const Mat3& current);

// Pose algebra: a * b, a^-1, and the pose of `b` seen from `a` (a^-1 b).
Pose compose(const Pose& a, const Pose& b);
Pose inverse(const Pose& a);
Pose relative(const Pose& a, const Pose& b);

// Wraps an angle to (-pi, pi].
double wrap_angle(double angle);
// Of the angles base + k * period (k integer), the one closest to `reference`.
double closest_equivalent(double base, double period, double reference);
// The heading of a horizontal-ish vector: atan2(y, x).
double heading(const Vec3& v);

}  // namespace qwm::envs::experts
