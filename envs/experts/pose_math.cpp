#include "envs/experts/pose_math.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace qwm::envs::experts {

Vec3 add(const Vec3& a, const Vec3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3 scale(const Vec3& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
double norm(const Vec3& a) { return std::sqrt(dot(a, a)); }
Vec3 normalized(const Vec3& a) {
  const double n = norm(a);
  if (!(n > 1e-12)) throw std::invalid_argument("cannot normalise a zero-length vector");
  return scale(a, 1.0 / n);
}

Mat3 identity() { return {1, 0, 0, 0, 1, 0, 0, 0, 1}; }

Mat3 mul(const Mat3& a, const Mat3& b) {
  Mat3 r{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      r[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
  return r;
}

Mat3 transpose(const Mat3& a) { return {a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]}; }

Vec3 rotate(const Mat3& r, const Vec3& v) {
  return {r[0] * v[0] + r[1] * v[1] + r[2] * v[2], r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
          r[6] * v[0] + r[7] * v[1] + r[8] * v[2]};
}

Vec3 column(const Mat3& r, int axis) { return {r[axis], r[3 + axis], r[6 + axis]}; }

Mat3 from_columns(const Vec3& x, const Vec3& y, const Vec3& z) {
  return {x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]};
}

Mat3 rot_z(double angle) {
  const double c = std::cos(angle), s = std::sin(angle);
  return {c, -s, 0, s, c, 0, 0, 0, 1};
}

Mat3 from_quat_wxyz(const std::array<double, 4>& q) {
  const double n = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  if (!(n > 1e-12)) throw std::invalid_argument("cannot build a rotation from a zero quaternion");
  const double w = q[0] / n, x = q[1] / n, y = q[2] / n, z = q[3] / n;
  return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
          2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}

Mat3 from_axis_angle(const Vec3& axis_angle) {
  const double angle = norm(axis_angle);
  if (angle < 1e-12) return identity();
  const Vec3 k = scale(axis_angle, 1.0 / angle);
  const double c = std::cos(angle), s = std::sin(angle), t = 1 - c;
  return {t * k[0] * k[0] + c,        t * k[0] * k[1] - s * k[2], t * k[0] * k[2] + s * k[1],
          t * k[0] * k[1] + s * k[2], t * k[1] * k[1] + c,        t * k[1] * k[2] - s * k[0],
          t * k[0] * k[2] - s * k[1], t * k[1] * k[2] + s * k[0], t * k[2] * k[2] + c};
}

Vec3 axis_angle(const Mat3& r) {
  const double cos_angle = std::clamp((r[0] + r[4] + r[8] - 1) / 2, -1.0, 1.0);
  const double angle = std::acos(cos_angle);
  const Vec3 skew{r[7] - r[5], r[2] - r[6], r[3] - r[1]};  // 2 sin(angle) * axis
  if (angle < 1e-9) return scale(skew, 0.5);
  if (angle < M_PI - 1e-4) return scale(skew, angle / (2 * std::sin(angle)));
  // Near pi the skew part vanishes: take the axis from the symmetric part, r = 2 k k^T - I.
  int i = 0;
  if (r[4] > r[0]) i = 1;
  if (r[8] > r[3 * i + i]) i = 2;
  Vec3 k{};
  k[i] = std::sqrt(std::max(0.0, (r[3 * i + i] + 1) / 2));
  for (int j = 0; j < 3; ++j)
    if (j != i) k[j] = (r[3 * i + j] + r[3 * j + i]) / (4 * k[i]);
  k = normalized(k);
  if (dot(k, skew) < 0) k = scale(k, -1);
  return scale(k, angle);
}

Vec3 rotation_error(const Mat3& target, const Mat3& current) {
  return axis_angle(mul(target, transpose(current)));
}

double rotation_angle(const Mat3& target, const Mat3& current) {
  return norm(rotation_error(target, current));
}

Pose compose(const Pose& a, const Pose& b) { return {add(a.pos, rotate(a.rot, b.pos)), mul(a.rot, b.rot)}; }

Pose inverse(const Pose& a) {
  const Mat3 rt = transpose(a.rot);
  return {scale(rotate(rt, a.pos), -1), rt};
}

Pose relative(const Pose& a, const Pose& b) { return compose(inverse(a), b); }

double wrap_angle(double angle) {
  angle = std::fmod(angle + M_PI, 2 * M_PI);
  if (angle <= 0) angle += 2 * M_PI;
  return angle - M_PI;
}

double closest_equivalent(double base, double period, double reference) {
  return base + period * std::round((reference - base) / period);
}

double heading(const Vec3& v) { return std::atan2(v[1], v[0]); }

}  // namespace qwm::envs::experts
