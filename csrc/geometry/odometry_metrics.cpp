// Visual-odometry metrics of SPEC §7 (see odometry_metrics.h).
#include "odometry_metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace asanet::geometry {
namespace {

[[noreturn]] void fail(const std::string& message) { throw std::invalid_argument(message); }

// Distance travelled along the ground truth up to each frame (the devkit's trajectoryDistances).
std::vector<double> travelled_distances(const PoseSequence& poses) {
  std::vector<double> distances(poses.size(), 0.0);
  for (std::size_t i = 1; i < poses.size(); ++i) {
    distances[i] = distances[i - 1] + (poses.translation(i) - poses.translation(i - 1)).norm();
  }
  return distances;
}

// The error E = inv(inv(P_a) P_b) inv(G_a) G_b of the estimated motion from frame a to frame b
// (SPEC §7), reduced to what the metrics read: trace(R_E) and |t_E|. With exact inverses,
//   R_E = inv(R_Pb) R_Pa inv(R_Ga) R_Gb,   t_E = inv(R_Pb) (M_a (t_Gb - t_Ga) - (t_Pb - t_Pa)),
// where M_a = R_Pa inv(R_Ga) depends on the first frame only, so a segment costs one 3x3
// inverse and three small products instead of three full transform inverses and products.
struct FirstFrame {
  Eigen::Matrix3d est_times_gt_inverse;  // M_a
  Eigen::Vector3d gt_translation;        // t_Ga
  Eigen::Vector3d est_translation;       // t_Pa (scaled)
};

inline FirstFrame first_frame(const Transform& gt_a, const Transform& est_a) {
  return {est_a.linear() * gt_a.linear().inverse(), gt_a.translation(), est_a.translation()};
}

struct MotionError {
  double rotation_angle;     // radians, acos(clamp((trace(R_E) - 1) / 2, -1, 1))
  double translation_norm;   // |t_E|, metres
};

inline MotionError motion_error(const FirstFrame& a, const Transform& gt_b, const Transform& est_b) {
  const Eigen::Matrix3d est_b_inverse = est_b.linear().inverse();
  const Eigen::Matrix3d left = a.est_times_gt_inverse * gt_b.linear();  // R_E = inv(R_Pb) left
  const double trace = (est_b_inverse.transpose().cwiseProduct(left)).sum();
  const Eigen::Vector3d difference = a.est_times_gt_inverse * (gt_b.translation() - a.gt_translation) -
                                     (est_b.translation() - a.est_translation);
  const double cosine = 0.5 * (trace - 1.0);
  return {std::acos(std::max(-1.0, std::min(1.0, cosine))), (est_b_inverse * difference).norm()};
}

Points mapped_positions(const PoseSequence& poses, const PoseMap& map) {
  Points points(3, static_cast<Eigen::Index>(poses.size()));
  for (std::size_t i = 0; i < poses.size(); ++i) {
    points.col(static_cast<Eigen::Index>(i)) = map.position(poses.translation(i));
  }
  return points;
}

}  // namespace

void check_trajectory(const PoseSequence& poses, const char* name) {
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const Transform pose = poses[i];
    if (!pose.matrix().allFinite()) {
      std::ostringstream message;
      message << name << " pose " << i << " is not finite (NaN or infinity)";
      fail(message.str());
    }
    if (!is_rotation(pose.linear())) {
      std::ostringstream message;
      message << name << " pose " << i << " has a rotation block that is not a rotation (max|R^T R - I| = "
              << orthonormality_error(pose.linear()) << ", det = " << pose.linear().determinant()
              << "; expected max|R^T R - I| <= " << kRotationTolerance << " and det > 0)";
      fail(message.str());
    }
  }
}

TrajectoryAlignment align_trajectories(const PoseSequence& gt, const PoseSequence& est, AlignmentMode mode) {
  if (gt.size() != est.size()) {
    std::ostringstream message;
    message << "gt and est must have the same number of poses, got " << gt.size() << " and " << est.size();
    fail(message.str());
  }
  if (gt.size() < 3) {
    std::ostringstream message;
    message << "odometry evaluation needs at least 3 poses, got " << gt.size();
    fail(message.str());
  }
  check_trajectory(gt, "gt");
  check_trajectory(est, "est");
  TrajectoryAlignment result;
  // c0_T_w for each trajectory: re-expression relative to the first frame.
  const Transform gt_c0_T_w = invert(gt[0]);
  const Transform est_c0_T_w = invert(est[0]);
  result.gt_map.linear = gt_c0_T_w.linear();
  result.gt_map.offset = gt_c0_T_w.translation();
  PoseMap est_relative;
  est_relative.linear = est_c0_T_w.linear();
  est_relative.offset = est_c0_T_w.translation();
  result.alignment = align_points(mapped_positions(est, est_relative), mapped_positions(gt, result.gt_map), mode,
                                  "est positions", "gt positions");
  // X -> s R X + t after the re-expression [L | c]: [R L R_i | s R (L t_i + c) + t].
  const Similarity& similarity = result.alignment;
  result.est_map.linear = similarity.rotation * est_relative.linear;
  result.est_map.scale = similarity.scale;
  result.est_map.offset = similarity.scale * (similarity.rotation * est_relative.offset) + similarity.translation;
  return result;
}

Trajectory map_poses(const PoseMap& map, const PoseSequence& poses) {
  Trajectory mapped;
  mapped.reserve(poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) mapped.push_back(map(poses[i]));
  return mapped;
}

OdometryMetrics odometry_metrics(const PoseSequence& gt, const PoseSequence& est, AlignmentMode mode,
                                 const std::vector<double>& lengths, std::size_t step) {
  if (step == 0) fail("step must be at least 1 frame, got 0");
  for (double length : lengths) {
    if (!(length > 0.0) || !std::isfinite(length)) {
      std::ostringstream message;
      message << "lengths must be positive and finite (metres), got " << length;
      fail(message.str());
    }
  }
  const TrajectoryAlignment aligned = align_trajectories(gt, est, mode);
  const std::size_t count = gt.size();
  const double scale = aligned.alignment.scale;

  OdometryMetrics metrics;
  metrics.alignment = aligned.alignment;

  // Motions inv(X_a) X_b do not see a transform applied on the left of every pose, which is what
  // re-expression (c0_T_w X) and a similarity of the world ([R | t] X with translations scaled
  // by s) are: the motions of the aligned estimate are those of the raw estimate with its
  // translations scaled by s, and the ground truth's are its raw ones. The segment errors and
  // RPE therefore read the raw poses (as the devkit does), with no per-pose re-expression.
  const auto est_scaled = [&](std::size_t i) {
    Transform pose = est[i];
    pose.translation() *= scale;
    return pose;
  };

  // KITTI segment errors (devkit calcSequenceErrors). The devkit's last frame of a segment is
  // the first frame whose distance is strictly greater than distances[first] + length; as the
  // distances never decrease, that frame never moves back when `first` advances, so one cursor
  // per length walks the sequence once instead of a search per segment.
  const std::vector<double> distances = travelled_distances(gt);
  std::vector<std::size_t> last_cursor(lengths.size(), 0);
  std::vector<LengthErrors> per_length(lengths.size());
  double translation_sum = 0.0;
  double rotation_sum = 0.0;
  for (std::size_t first = 0; first < count; first += step) {
    const FirstFrame segment_start = first_frame(gt[first], est_scaled(first));
    for (std::size_t k = 0; k < lengths.size(); ++k) {
      const double length = lengths[k];
      const double end_distance = distances[first] + length;
      std::size_t& last = last_cursor[k];
      last = std::max(last, first);
      while (last < count && !(distances[last] > end_distance)) ++last;
      if (last == count) continue;
      const MotionError error = motion_error(segment_start, gt[last], est_scaled(last));
      const double translation_error = error.translation_norm / length;
      const double rotation_error = error.rotation_angle / length;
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
    squared_sum +=
        (aligned.gt_map.position(gt.translation(i)) - aligned.est_map.position(est.translation(i))).squaredNorm();
  }
  metrics.ate = std::sqrt(squared_sum / static_cast<double>(count));

  // RPE: frame-to-frame errors, averaged.
  double rpe_translation_sum = 0.0;
  double rpe_rotation_sum = 0.0;
  Transform gt_next = gt[0];
  Transform est_next = est_scaled(0);
  for (std::size_t i = 0; i + 1 < count; ++i) {
    const FirstFrame current = first_frame(gt_next, est_next);
    gt_next = gt[i + 1];
    est_next = est_scaled(i + 1);
    const MotionError error = motion_error(current, gt_next, est_next);
    rpe_translation_sum += error.translation_norm;
    rpe_rotation_sum += error.rotation_angle;
  }
  metrics.rpe_translation = rpe_translation_sum / static_cast<double>(count - 1);
  metrics.rpe_rotation = rpe_rotation_sum / static_cast<double>(count - 1);
  return metrics;
}

}  // namespace asanet::geometry
