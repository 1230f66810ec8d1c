// Visual-odometry metrics of SPEC §7 (see odometry_metrics.h).
#include "odometry_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace asanet::geometry {
namespace {

// Distance travelled along the trajectory up to each frame (the devkit's trajectoryDistances).
std::vector<double> travelled_distances(const Trajectory& poses) {
  std::vector<double> distances(poses.size(), 0.0);
  for (std::size_t i = 1; i < poses.size(); ++i) {
    distances[i] = distances[i - 1] + (poses[i].translation() - poses[i - 1].translation()).norm();
  }
  return distances;
}

// E = inv(inv(P_a) P_b) inv(G_a) G_b: the error of the estimated motion from frame a to frame b.
Transform motion_error(const Trajectory& gt, const Trajectory& est, std::size_t a, std::size_t b) {
  const Transform gt_motion = invert(gt[a]) * gt[b];
  const Transform est_motion = invert(est[a]) * est[b];
  return invert(est_motion) * gt_motion;
}

Points positions(const Trajectory& poses) {
  Points points(3, static_cast<Eigen::Index>(poses.size()));
  for (std::size_t i = 0; i < poses.size(); ++i) points.col(static_cast<Eigen::Index>(i)) = poses[i].translation();
  return points;
}

}  // namespace

void check_trajectory(const Trajectory& trajectory, const char* name) {
  for (std::size_t i = 0; i < trajectory.size(); ++i) {
    const Transform& pose = trajectory[i];
    if (!pose.matrix().allFinite()) {
      std::ostringstream message;
      message << name << " pose " << i << " is not finite (NaN or infinity)";
      throw std::invalid_argument(message.str());
    }
    if (!is_rotation(pose.linear())) {
      std::ostringstream message;
      message << name << " pose " << i << " has a rotation block that is not a rotation (max|R^T R - I| = "
              << orthonormality_error(pose.linear()) << ", det = " << pose.linear().determinant()
              << "; expected max|R^T R - I| <= " << kRotationTolerance << " and det > 0)";
      throw std::invalid_argument(message.str());
    }
  }
}

AlignedTrajectories align_trajectories(const Trajectory& gt, const Trajectory& est, AlignmentMode mode) {
  if (gt.size() != est.size()) {
    std::ostringstream message;
    message << "gt and est must have the same number of poses, got " << gt.size() << " and " << est.size();
    throw std::invalid_argument(message.str());
  }
  if (gt.size() < 3) {
    std::ostringstream message;
    message << "odometry evaluation needs at least 3 poses, got " << gt.size();
    throw std::invalid_argument(message.str());
  }
  check_trajectory(gt, "gt");
  check_trajectory(est, "est");
  AlignedTrajectories aligned;
  aligned.gt = relative_to_first_frame(gt);
  const Trajectory est_relative = relative_to_first_frame(est);
  aligned.alignment =
      align_points(positions(est_relative), positions(aligned.gt), mode, "est positions", "gt positions");
  aligned.est = apply_similarity(aligned.alignment, est_relative);
  return aligned;
}

OdometryMetrics odometry_metrics(const Trajectory& gt_input, const Trajectory& est_input, AlignmentMode mode,
                                 const std::vector<double>& lengths, std::size_t step) {
  if (step == 0) throw std::invalid_argument("step must be at least 1 frame, got 0");
  for (double length : lengths) {
    if (!(length > 0.0) || !std::isfinite(length)) {
      std::ostringstream message;
      message << "lengths must be positive and finite (metres), got " << length;
      throw std::invalid_argument(message.str());
    }
  }
  const AlignedTrajectories aligned = align_trajectories(gt_input, est_input, mode);
  const Trajectory& gt = aligned.gt;
  const Trajectory& est = aligned.est;
  const std::size_t count = gt.size();

  OdometryMetrics metrics;
  metrics.alignment = aligned.alignment;

  // KITTI segment errors (devkit calcSequenceErrors). The distances never decrease, so the
  // devkit's linear search for the last frame is a binary search for the first distance
  // strictly greater than distances[first] + length.
  const std::vector<double> distances = travelled_distances(gt);
  std::vector<LengthErrors> per_length(lengths.size());
  double translation_sum = 0.0;
  double rotation_sum = 0.0;
  for (std::size_t first = 0; first < count; first += step) {
    for (std::size_t k = 0; k < lengths.size(); ++k) {
      const double length = lengths[k];
      const auto last_it = std::upper_bound(distances.begin() + static_cast<std::ptrdiff_t>(first),
                                            distances.end(), distances[first] + length);
      if (last_it == distances.end()) continue;
      const std::size_t last = static_cast<std::size_t>(last_it - distances.begin());
      const Transform error = motion_error(gt, est, first, last);
      const double translation_error = error.translation().norm() / length;
      const double rotation_error = rotation_angle_from_trace(error.linear()) / length;
      per_length[k].segments += 1;
      per_length[k].translation_error += translation_error;
      per_length[k].rotation_error += rotation_error;
      translation_sum += translation_error;
      rotation_sum += rotation_error;
      metrics.segments += 1;
    }
  }
  for (std::size_t k = 0; k < lengths.size(); ++k) {
    LengthErrors& errors = per_length[k];
    errors.length = lengths[k];
    if (errors.segments == 0) continue;
    errors.translation_error /= static_cast<double>(errors.segments);
    errors.rotation_error /= static_cast<double>(errors.segments);
    metrics.per_length.push_back(errors);
  }
  const double nan = std::numeric_limits<double>::quiet_NaN();
  metrics.translation_error = metrics.segments ? translation_sum / static_cast<double>(metrics.segments) : nan;
  metrics.rotation_error = metrics.segments ? rotation_sum / static_cast<double>(metrics.segments) : nan;

  // ATE: RMSE of the aligned positions.
  double squared_sum = 0.0;
  for (std::size_t i = 0; i < count; ++i) {
    squared_sum += (gt[i].translation() - est[i].translation()).squaredNorm();
  }
  metrics.ate = std::sqrt(squared_sum / static_cast<double>(count));

  // RPE: frame-to-frame motion errors, averaged.
  double rpe_translation_sum = 0.0;
  double rpe_rotation_sum = 0.0;
  for (std::size_t i = 0; i + 1 < count; ++i) {
    const Transform error = motion_error(gt, est, i, i + 1);
    rpe_translation_sum += error.translation().norm();
    rpe_rotation_sum += rotation_angle_from_trace(error.linear());
  }
  metrics.rpe_translation = rpe_translation_sum / static_cast<double>(count - 1);
  metrics.rpe_rotation = rpe_rotation_sum / static_cast<double>(count - 1);
  return metrics;
}

}  // namespace asanet::geometry
