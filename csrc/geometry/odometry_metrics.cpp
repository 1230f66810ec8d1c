// Visual-odometry metrics (docs/evaluation.md, visual odometry; see odometry_metrics.h).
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
// (docs/evaluation.md, visual odometry), reduced to what the metrics read: trace(R_E) and
// |t_E|. With exact inverses,
//   R_E = inv(R_Pb) R_Pa inv(R_Ga) R_Gb,   t_E = inv(R_Pb) (M_a (t_Gb - t_Ga) - (t_Pb - t_Pa)),
// where M_a = R_Pa inv(R_Ga) depends on the first frame only. inv(R_Pb) = adj(R_Pb) / det(R_Pb),
// so a segment costs one adjugate and three 3x3 products, read in place from the pose rows,
// instead of three transform inverses and products.
//
// Written on plain arrays: with 3-vectors and strided rows, Eigen's SSE2 packets cost more
// shuffles than they save, and this loop runs once per segment and per frame.
struct FirstFrame {
  double m[3][3];             // M_a = R_Pa inv(R_Ga), row-major
  double gt_translation[3];   // t_Ga
  double est_translation[3];  // t_Pa, scaled
};

// Pose numbers p, row-major [R | t]: R(r, c) = p[4 r + c], t(r) = p[4 r + 3].
inline double rotation_entry(const double* p, int row, int col) { return p[4 * row + col]; }

// Adjugate (transposed cofactors) of the rotation block: adj(R) R = det(R) I.
inline void adjugate(const double* p, double adj[3][3]) {
  const auto r = [p](int row, int col) { return rotation_entry(p, row, col); };
  adj[0][0] = r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1);
  adj[0][1] = r(0, 2) * r(2, 1) - r(0, 1) * r(2, 2);
  adj[0][2] = r(0, 1) * r(1, 2) - r(0, 2) * r(1, 1);
  adj[1][0] = r(1, 2) * r(2, 0) - r(1, 0) * r(2, 2);
  adj[1][1] = r(0, 0) * r(2, 2) - r(0, 2) * r(2, 0);
  adj[1][2] = r(0, 2) * r(1, 0) - r(0, 0) * r(1, 2);
  adj[2][0] = r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0);
  adj[2][1] = r(0, 1) * r(2, 0) - r(0, 0) * r(2, 1);
  adj[2][2] = r(0, 0) * r(1, 1) - r(0, 1) * r(1, 0);
}

inline double determinant_from_adjugate(const double* p, const double adj[3][3]) {
  return p[0] * adj[0][0] + p[1] * adj[1][0] + p[2] * adj[2][0];
}

inline FirstFrame first_frame(const double* gt_a, const double* est_a, double scale) {
  double adj[3][3];
  adjugate(gt_a, adj);
  const double inverse_determinant = 1.0 / determinant_from_adjugate(gt_a, adj);
  FirstFrame frame;
  for (int row = 0; row < 3; ++row) {
    for (int col = 0; col < 3; ++col) {
      double sum = 0.0;
      for (int k = 0; k < 3; ++k) sum += rotation_entry(est_a, row, k) * adj[k][col];
      frame.m[row][col] = sum * inverse_determinant;
    }
    frame.gt_translation[row] = gt_a[4 * row + 3];
    frame.est_translation[row] = scale * est_a[4 * row + 3];
  }
  return frame;
}

struct MotionError {
  double rotation_angle;    // radians, acos(clamp((trace(R_E) - 1) / 2, -1, 1))
  double translation_norm;  // |t_E|, metres
};

inline MotionError motion_error(const FirstFrame& a, const double* gt_b, const double* est_b, double scale) {
  double adj[3][3];
  adjugate(est_b, adj);
  const double inverse_determinant = 1.0 / determinant_from_adjugate(est_b, adj);
  // R_E = inv(R_Pb) L with L = M_a R_Gb: trace(R_E) = sum_rc adj(r, c) L(c, r) / det.
  double trace = 0.0;
  for (int c = 0; c < 3; ++c) {
    for (int r = 0; r < 3; ++r) {
      const double left = a.m[c][0] * rotation_entry(gt_b, 0, r) + a.m[c][1] * rotation_entry(gt_b, 1, r) +
                          a.m[c][2] * rotation_entry(gt_b, 2, r);
      trace += adj[r][c] * left;
    }
  }
  trace *= inverse_determinant;
  double gt_step[3], difference[3];
  for (int row = 0; row < 3; ++row) gt_step[row] = gt_b[4 * row + 3] - a.gt_translation[row];
  for (int row = 0; row < 3; ++row) {
    difference[row] = a.m[row][0] * gt_step[0] + a.m[row][1] * gt_step[1] + a.m[row][2] * gt_step[2] -
                      (scale * est_b[4 * row + 3] - a.est_translation[row]);
  }
  double squared_norm = 0.0;
  for (int row = 0; row < 3; ++row) {
    const double t = adj[row][0] * difference[0] + adj[row][1] * difference[1] + adj[row][2] * difference[2];
    squared_norm += t * t;
  }
  return {rotation_angle_from_trace(trace), std::sqrt(squared_norm) * std::abs(inverse_determinant)};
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
    // Fast test on the raw numbers: the columns c_j of R (entries m[j], m[4 + j], m[8 + j]) must
    // be orthonormal and right-handed, and all 12 numbers finite (a NaN or infinity makes the sum
    // non-finite). Only a pose failing it is examined again to word the error.
    const double* m = poses.data(i);
    const double c00 = m[0] * m[0] + m[4] * m[4] + m[8] * m[8];
    const double c11 = m[1] * m[1] + m[5] * m[5] + m[9] * m[9];
    const double c22 = m[2] * m[2] + m[6] * m[6] + m[10] * m[10];
    const double c01 = m[0] * m[1] + m[4] * m[5] + m[8] * m[9];
    const double c02 = m[0] * m[2] + m[4] * m[6] + m[8] * m[10];
    const double c12 = m[1] * m[2] + m[5] * m[6] + m[9] * m[10];
    const double determinant = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
                               m[2] * (m[4] * m[9] - m[5] * m[8]);
    double sum = 0.0;
    for (int k = 0; k < 12; ++k) sum += m[k];
    const double deviation = std::max({std::abs(c00 - 1.0), std::abs(c11 - 1.0), std::abs(c22 - 1.0),
                                       std::abs(c01), std::abs(c02), std::abs(c12)});
    if (std::isfinite(sum) && deviation <= kRotationTolerance && determinant > 0.0) continue;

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

namespace {

//! Refuses a step of 0 frames and segment lengths that are not positive and finite.
void check_segments(const std::vector<double>& lengths, std::size_t step) {
  if (step == 0) fail("step must be at least 1 frame, got 0");
  for (double length : lengths) {
    if (!(length > 0.0) || !std::isfinite(length)) {
      std::ostringstream message;
      message << "lengths must be positive and finite (metres), got " << length;
      fail(message.str());
    }
  }
}

//! KITTI segment errors (devkit calcSequenceErrors) into metrics: segments, per_length,
//! translation_error and rotation_error. The devkit's last frame of a segment is the first frame
//! whose distance is strictly greater than distances[first] + length; as the distances never
//! decrease, that frame never moves back when `first` advances, so one cursor per length walks
//! the sequence once instead of a search per segment.
void add_segment_errors(const PoseSequence& gt, const PoseSequence& est, double scale,
                        const std::vector<double>& lengths, std::size_t step, OdometryMetrics& metrics) {
  const std::size_t count = gt.size();
  const std::vector<double> distances = travelled_distances(gt);
  std::vector<std::size_t> last_cursor(lengths.size(), 0);
  std::vector<LengthErrors> per_length(lengths.size());
  double translation_sum = 0.0;
  double rotation_sum = 0.0;
  for (std::size_t first = 0; first < count; first += step) {
    const FirstFrame segment_start = first_frame(gt.data(first), est.data(first), scale);
    for (std::size_t k = 0; k < lengths.size(); ++k) {
      const double length = lengths[k];
      const double end_distance = distances[first] + length;
      std::size_t& last = last_cursor[k];
      last = std::max(last, first);
      while (last < count && !(distances[last] > end_distance)) ++last;
      if (last == count) continue;
      const MotionError error = motion_error(segment_start, gt.data(last), est.data(last), scale);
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
}

//! RPE into metrics: the frame-to-frame errors, averaged.
void add_relative_pose_errors(const PoseSequence& gt, const PoseSequence& est, double scale,
                              OdometryMetrics& metrics) {
  const std::size_t count = gt.size();
  double rpe_translation_sum = 0.0;
  double rpe_rotation_sum = 0.0;
  for (std::size_t i = 0; i + 1 < count; ++i) {
    const FirstFrame current = first_frame(gt.data(i), est.data(i), scale);
    const MotionError error = motion_error(current, gt.data(i + 1), est.data(i + 1), scale);
    rpe_translation_sum += error.translation_norm;
    rpe_rotation_sum += error.rotation_angle;
  }
  metrics.rpe_translation = rpe_translation_sum / static_cast<double>(count - 1);
  metrics.rpe_rotation = rpe_rotation_sum / static_cast<double>(count - 1);
}

}  // namespace

OdometryMetrics odometry_metrics(const PoseSequence& gt, const PoseSequence& est, AlignmentMode mode,
                                 const std::vector<double>& lengths, std::size_t step) {
  check_segments(lengths, step);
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
  add_segment_errors(gt, est, scale, lengths, step, metrics);

  // ATE: RMSE of the aligned positions.
  double squared_sum = 0.0;
  for (std::size_t i = 0; i < count; ++i) {
    squared_sum +=
        (aligned.gt_map.position(gt.translation(i)) - aligned.est_map.position(est.translation(i))).squaredNorm();
  }
  metrics.ate = std::sqrt(squared_sum / static_cast<double>(count));

  add_relative_pose_errors(gt, est, scale, metrics);
  return metrics;
}

}  // namespace asanet::geometry
