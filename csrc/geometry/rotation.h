// SO(3) maps used by the pose conventions (docs/conventions.md, poses): Rodrigues' formula
// R = exp([r]x) and its inverse, and unit quaternions (TUM files store qx qy qz qw).
//
// Both directions are stable over the whole range of angles: the exponential switches to its
// Taylor series near 0, and the logarithm goes through Eigen's quaternion extraction
// (Shepperd's method, which picks the best-conditioned diagonal entry) so that it stays exact
// near pi, where the antisymmetric part of R vanishes and the textbook formula breaks down.
#pragma once

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <limits>

namespace asanet::geometry {

// Below this angle (radians) the exponential uses its Taylor series; the truncation error of
// the series there is below theta^6 / 5040 < 1e-22.
inline constexpr double kSmallAngle = 1e-3;

// Largest deviation max|R^T R - I| accepted for a rotation block read from a file or given by a
// caller: trajectory files print 7 to 9 significant digits, so real rotations are orthonormal
// only to about 1e-6.
inline constexpr double kRotationTolerance = 1e-4;

inline Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d result;
  result << 0.0, -v.z(), v.y(),
            v.z(), 0.0, -v.x(),
            -v.y(), v.x(), 0.0;
  return result;
}

// R = exp([r]x) = I + sin(theta)/theta [r]x + (1 - cos(theta))/theta^2 [r]x^2, theta = |r|.
inline Eigen::Matrix3d rotation_from_axis_angle(const Eigen::Vector3d& axis_angle) {
  const double theta_squared = axis_angle.squaredNorm();
  const double theta = std::sqrt(theta_squared);
  if (theta >= kSmallAngle) {
    return Eigen::AngleAxisd(theta, axis_angle / theta).toRotationMatrix();
  }
  // sin(theta)/theta and (1 - cos(theta))/theta^2 as series: no division by a vanishing angle.
  const double sin_over_theta = 1.0 - theta_squared / 6.0 * (1.0 - theta_squared / 20.0);
  const double one_minus_cos_over_theta_squared =
      0.5 - theta_squared / 24.0 * (1.0 - theta_squared / 30.0);
  const Eigen::Matrix3d k = skew(axis_angle);
  return Eigen::Matrix3d::Identity() + sin_over_theta * k + one_minus_cos_over_theta_squared * (k * k);
}

// Unit quaternion with non-negative w (the rotation angle then lies in [0, pi]).
inline Eigen::Quaterniond canonical_quaternion(const Eigen::Matrix3d& rotation) {
  Eigen::Quaterniond q(rotation);
  q.normalize();
  if (q.w() < 0.0) q.coeffs() = -q.coeffs();
  return q;
}

// r = log(R)^v, the axis-angle vector with |r| in [0, pi].
inline Eigen::Vector3d axis_angle_from_rotation(const Eigen::Matrix3d& rotation) {
  const Eigen::Quaterniond q = canonical_quaternion(rotation);
  const double sin_half = q.vec().norm();
  if (sin_half < 1e-12) {
    // theta = 2 atan2(s, w) ~ 2 s / w, w ~ 1: first order is exact to double precision here.
    return (2.0 / q.w()) * q.vec();
  }
  const double theta = 2.0 * std::atan2(sin_half, q.w());
  return (theta / sin_half) * q.vec();
}

// Rotation angle of a (nearly) orthonormal matrix from its trace, as the KITTI devkit defines it
// (docs/evaluation.md, visual odometry): acos(clamp((trace(R) - 1) / 2, -1, 1)), in radians.
inline double rotation_angle_from_trace(double trace) {
  const double cosine = 0.5 * (trace - 1.0);
  return std::acos(std::max(-1.0, std::min(1.0, cosine)));
}

// max|R^T R - I| from the six distinct entries of the Gram matrix of the columns (NaN if R has
// a NaN entry); a rotation has 0.
inline double orthonormality_error(const Eigen::Matrix3d& rotation) {
  const auto c0 = rotation.col(0);
  const auto c1 = rotation.col(1);
  const auto c2 = rotation.col(2);
  const double diagonal = std::max({std::abs(c0.squaredNorm() - 1.0), std::abs(c1.squaredNorm() - 1.0),
                                    std::abs(c2.squaredNorm() - 1.0)});
  const double off_diagonal = std::max({std::abs(c0.dot(c1)), std::abs(c0.dot(c2)), std::abs(c1.dot(c2))});
  const double error = std::max(diagonal, off_diagonal);
  return rotation.allFinite() ? error : std::numeric_limits<double>::quiet_NaN();
}

// Orthonormal to kRotationTolerance, right-handed (det > 0) and finite.
inline bool is_rotation(const Eigen::Matrix3d& rotation) {
  return orthonormality_error(rotation) <= kRotationTolerance && rotation.determinant() > 0.0;
}

}  // namespace asanet::geometry
