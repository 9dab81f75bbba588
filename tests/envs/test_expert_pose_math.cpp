// Hand-checkable answers for the experts' rigid-body helpers and the Wilson interval.
#include <gtest/gtest.h>

#include <cmath>

#include "envs/experts/expert.h"
#include "envs/experts/pose_math.h"

namespace ex = qwm::envs::experts;

TEST(ExpertPoseMath, AxisAngleOfAQuarterTurnAboutZ) {
  const ex::Vec3 aa = ex::axis_angle(ex::rot_z(M_PI / 2));
  EXPECT_NEAR(aa[0], 0, 1e-12);
  EXPECT_NEAR(aa[1], 0, 1e-12);
  EXPECT_NEAR(aa[2], M_PI / 2, 1e-12);
  // rot_z(pi/2) takes x to y.
  const ex::Vec3 y = ex::rotate(ex::rot_z(M_PI / 2), {1, 0, 0});
  EXPECT_NEAR(y[0], 0, 1e-12);
  EXPECT_NEAR(y[1], 1, 1e-12);
}

TEST(ExpertPoseMath, AxisAngleRoundTripsIncludingNearPi) {
  for (const ex::Vec3 aa : {ex::Vec3{0.3, -0.2, 0.1}, ex::Vec3{0, 0, 0}, ex::Vec3{0, M_PI - 1e-6, 0},
                            ex::Vec3{M_PI / std::sqrt(2.0) - 1e-7, M_PI / std::sqrt(2.0) - 1e-7, 0}}) {
    const ex::Vec3 back = ex::axis_angle(ex::from_axis_angle(aa));
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(back[i], aa[i], 1e-5) << i;
  }
}

TEST(ExpertPoseMath, QuaternionMatchesAxisAngle) {
  // 90 degrees about x: w = cos 45, x = sin 45.
  const ex::Mat3 r = ex::from_quat_wxyz({std::sqrt(0.5), std::sqrt(0.5), 0, 0});
  const ex::Mat3 expected = ex::from_axis_angle({M_PI / 2, 0, 0});
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(r[i], expected[i], 1e-12);
}

TEST(ExpertPoseMath, RotationErrorIsTheWorldFrameDelta) {
  const ex::Mat3 current = ex::from_axis_angle({0.2, 0.1, -0.4});
  const ex::Vec3 delta{0.05, -0.3, 0.2};
  const ex::Mat3 target = ex::mul(ex::from_axis_angle(delta), current);  // goal_R = exp(dr) R (the OSC law)
  const ex::Vec3 err = ex::rotation_error(target, current);
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(err[i], delta[i], 1e-9);
}

TEST(ExpertPoseMath, ComposeInverseAndRelative) {
  ex::Pose a{{1, 2, 3}, ex::rot_z(0.7)};
  ex::Pose b{{-0.5, 0.1, 0.2}, ex::from_axis_angle({0.1, 0.2, 0.3})};
  const ex::Pose ab = ex::compose(a, b);
  const ex::Pose back = ex::relative(a, ab);  // a^-1 (a b) = b
  for (int i = 0; i < 3; ++i) EXPECT_NEAR(back.pos[i], b.pos[i], 1e-12);
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(back.rot[i], b.rot[i], 1e-12);
  // A point 1 m along a's x axis: a = yaw 0.7 about z at (1, 2, 3).
  const ex::Pose p = ex::compose(a, ex::Pose{{1, 0, 0}, ex::identity()});
  EXPECT_NEAR(p.pos[0], 1 + std::cos(0.7), 1e-12);
  EXPECT_NEAR(p.pos[1], 2 + std::sin(0.7), 1e-12);
}

TEST(ExpertPoseMath, AnglesWrapAndSnapToSymmetries) {
  EXPECT_NEAR(ex::wrap_angle(3 * M_PI / 2), -M_PI / 2, 1e-12);
  EXPECT_NEAR(ex::wrap_angle(-M_PI), M_PI, 1e-12);
  // A cube looks the same every quarter turn: from 0.1 rad, 2.0 rad is best reached as 2.0 - pi/2.
  EXPECT_NEAR(ex::closest_equivalent(2.0, M_PI / 2, 0.1), 2.0 - M_PI / 2, 1e-12);
  EXPECT_THROW(ex::normalized({0, 0, 0}), std::invalid_argument);
}

TEST(ExpertWilson, MatchesPublishedValues) {
  // 8 of 10: (0.4902, 0.9433), the textbook example of the Wilson score interval.
  auto [low, high] = qwm::envs::wilson_interval(8, 10);
  EXPECT_NEAR(low, 0.4902, 1e-4);
  EXPECT_NEAR(high, 0.9433, 1e-4);
  std::tie(low, high) = qwm::envs::wilson_interval(50, 50);
  EXPECT_NEAR(low, 0.92865, 1e-4);
  EXPECT_DOUBLE_EQ(high, 1.0);
  std::tie(low, high) = qwm::envs::wilson_interval(0, 50);
  EXPECT_DOUBLE_EQ(low, 0.0);
  EXPECT_NEAR(high, 0.07135, 1e-4);
  EXPECT_THROW(qwm::envs::wilson_interval(3, 0), std::invalid_argument);
  EXPECT_THROW(qwm::envs::wilson_interval(5, 4), std::invalid_argument);
}
