// SE(3) and Sim(3) transforms and trajectories (docs/conventions.md: poses, trajectories).
//
// A transform is stored as Eigen's compact affine [A | t] (3x4). For SE(3), A = R is a rotation;
// for Sim(3), A = s R with s > 0. `a_T_b` maps points in frame b to frame a: X_a = a_T_b X_b.
// A trajectory is a sequence of camera-to-world poses w_T_ci.
#pragma once

#include "rotation.h"

#include <Eigen/Geometry>

#include <cstddef>
#include <vector>

namespace asanet::geometry {

using Transform = Eigen::Transform<double, 3, Eigen::AffineCompact>;
using Trajectory = std::vector<Transform>;

// The 6-vector (rx, ry, rz, tx, ty, tz) -> [exp([r]x) | t].
inline Transform transform_from_pose_vector(const Eigen::Matrix<double, 6, 1>& pose_vector) {
  Transform transform;
  transform.linear() = rotation_from_axis_angle(pose_vector.head<3>());
  transform.translation() = pose_vector.tail<3>();
  return transform;
}

// [R | t] -> (log(R)^v, t); R must be a rotation.
inline Eigen::Matrix<double, 6, 1> pose_vector_from_transform(const Transform& transform) {
  Eigen::Matrix<double, 6, 1> pose_vector;
  pose_vector.head<3>() = axis_angle_from_rotation(transform.linear());
  pose_vector.tail<3>() = transform.translation();
  return pose_vector;
}

// Exact inverse [A^-1 | -A^-1 t] of an SE(3) or Sim(3) transform. The KITTI devkit inverts the
// full matrix too (rather than transposing R), which matters for rotations printed with 7 digits.
// Written out on the fixed-size blocks (rather than Transform::inverse) so that it inlines into
// the metric loops.
inline Transform invert(const Transform& transform) {
  Transform inverse;
  inverse.linear() = transform.linear().inverse();
  inverse.translation().noalias() = -(inverse.linear() * transform.translation());
  return inverse;
}

// a_T_c = a_T_b b_T_c on the fixed-size blocks (inlines, unlike Transform::operator*).
inline Transform compose(const Transform& a_T_b, const Transform& b_T_c) {
  Transform a_T_c;
  a_T_c.linear().noalias() = a_T_b.linear() * b_T_c.linear();
  a_T_c.translation().noalias() = a_T_b.linear() * b_T_c.translation();
  a_T_c.translation() += a_T_b.translation();
  return a_T_c;
}

// Relative poses of a trajectory, in the direction MotionNet predicts them (docs/conventions.md,
// trajectories):
// c(i+1)_T_ci = inv(w_T_c(i+1)) w_T_ci, one fewer than the poses.
inline Trajectory relative_poses(const Trajectory& w_T_c) {
  Trajectory next_T_current;
  if (w_T_c.size() < 2) return next_T_current;
  next_T_current.reserve(w_T_c.size() - 1);
  for (std::size_t i = 0; i + 1 < w_T_c.size(); ++i) {
    next_T_current.push_back(compose(invert(w_T_c[i + 1]), w_T_c[i]));
  }
  return next_T_current;
}

// Chains frame-to-frame predictions into camera-to-world poses (docs/conventions.md, trajectories):
// w_T_c0 = first_pose, w_T_c(i+1) = w_T_ci inv(c(i+1)_T_ci).
inline Trajectory chain_relative_poses(const Trajectory& next_T_current, const Transform& first_pose) {
  Trajectory w_T_c;
  w_T_c.reserve(next_T_current.size() + 1);
  w_T_c.push_back(first_pose);
  for (const Transform& motion : next_T_current) {
    w_T_c.push_back(compose(w_T_c.back(), invert(motion)));
  }
  return w_T_c;
}

// A similarity (s, R, t) acting on world points X -> s R X + t.
struct Similarity {
  double scale = 1.0;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();
};

// Moves camera poses into the world the similarity maps to: the camera centre t_i goes to
// s R t_i + t and the orientation to R R_i, so the poses stay rigid (scale is a property of the
// world, not of the camera).
inline Trajectory apply_similarity(const Similarity& similarity, const Trajectory& w_T_c) {
  Trajectory moved;
  moved.reserve(w_T_c.size());
  for (const Transform& pose : w_T_c) {
    Transform result;
    result.linear() = similarity.rotation * pose.linear();
    result.translation() =
        similarity.scale * (similarity.rotation * pose.translation()) + similarity.translation;
    moved.push_back(result);
  }
  return moved;
}

}  // namespace asanet::geometry
