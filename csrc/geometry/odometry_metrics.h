// Visual-odometry metrics (docs/evaluation.md, visual odometry): KITTI devkit segment errors,
// ATE and RPE.
//
// The evaluation reads the poses in place from the caller's row-major buffers and applies the
// re-expression and the alignment on the fly, so a full KITTI sequence is evaluated without
// copying either trajectory (at 4541 poses, fresh buffers cost more in page faults than the
// arithmetic itself). Motions between frames are invariant to both (see odometry_metrics.cpp),
// so segment errors and RPE read the raw poses, with the estimate's translations scaled.
#pragma once

#include "se3.h"
#include "umeyama.h"

#include <Eigen/Core>

#include <cstddef>
#include <vector>

namespace asanet::geometry {

// A read-only view of N poses stored row-major as 3x4 (stride 12) or 4x4 (stride 16) doubles.
class PoseSequence {
 public:
  PoseSequence(const double* data, std::size_t count, std::size_t stride)
      : data_(data), count_(count), stride_(stride) {}

  std::size_t size() const { return count_; }
  Transform operator[](std::size_t i) const {
    Transform pose;
    pose.matrix() = Eigen::Map<const Eigen::Matrix<double, 3, 4, Eigen::RowMajor>>(data_ + i * stride_);
    return pose;
  }
  // The 12 numbers of pose i, row-major [R | t].
  const double* data(std::size_t i) const { return data_ + i * stride_; }
  Eigen::Vector3d translation(std::size_t i) const {
    const double* row = data_ + i * stride_;
    return {row[3], row[7], row[11]};
  }

 private:
  const double* data_;
  std::size_t count_;
  std::size_t stride_;
};

// The map P -> [M R_P | s M t_P + d] that re-expresses a pose relative to the first frame,
// c0_T_w = [L | c] = inv(w_T_c0), and then applies the alignment X -> s R X + t: M = R L,
// d = s R c + t. With s = 1 and R = I, t = 0 it is the left-multiplication by c0_T_w.
struct PoseMap {
  Eigen::Matrix3d linear = Eigen::Matrix3d::Identity();
  double scale = 1.0;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();

  Transform operator()(const Transform& pose) const {
    Transform mapped;
    mapped.linear() = linear * pose.linear();
    mapped.translation() = scale * (linear * pose.translation()) + offset;
    return mapped;
  }
  Eigen::Vector3d position(const Eigen::Vector3d& translation) const {
    return scale * (linear * translation) + offset;
  }
};

// Mean errors of the segments of one length.
struct LengthErrors {
  double length = 0.0;             // metres
  std::size_t segments = 0;        // segments of this length in the sequence
  double translation_error = 0.0;  // mean |t_E| / length (fraction, not %)
  double rotation_error = 0.0;     // mean angle(R_E) / length (rad / m)
};

struct OdometryMetrics {
  std::size_t segments = 0;              // all segments of all lengths
  double translation_error = 0.0;        // mean over all segments of |t_E| / length (NaN if none)
  double rotation_error = 0.0;           // mean over all segments of angle(R_E) / length, rad / m
  std::vector<LengthErrors> per_length;  // only lengths with at least one segment
  double ate = 0.0;                      // RMSE of aligned positions, metres
  double rpe_translation = 0.0;          // mean frame-to-frame |t_E|, metres
  double rpe_rotation = 0.0;             // mean frame-to-frame angle(R_E), radians
  Similarity alignment;                  // the similarity applied to the estimate
};

// Both trajectories re-expressed relative to their first frame, the estimate aligned to the ground
// truth on positions with `mode` (docs/evaluation.md, visual odometry): the maps to apply to gt and
// est poses.
struct TrajectoryAlignment {
  PoseMap gt_map;
  PoseMap est_map;
  Similarity alignment;
};

// Checks: same length, at least 3 poses, finite, rotation blocks are rotations.
TrajectoryAlignment align_trajectories(const PoseSequence& gt, const PoseSequence& est, AlignmentMode mode);

// Applies a PoseMap to every pose.
Trajectory map_poses(const PoseMap& map, const PoseSequence& poses);

// The metrics (docs/evaluation.md, visual odometry) on the aligned trajectories. Segments follow
// the KITTI devkit: a segment starts every `step` frames; for each length L, its last frame is the
// first frame whose travelled ground-truth distance exceeds that of the first frame plus L
// (segments without one are skipped); E = inv(inv(P_f) P_l) inv(G_f) G_l;
// r = angle(R_E) / L, t = |t_E| / L.
OdometryMetrics odometry_metrics(const PoseSequence& gt, const PoseSequence& est, AlignmentMode mode,
                                 const std::vector<double>& lengths, std::size_t step);

// Checks that the poses have finite entries and rotation blocks; `name` appears in errors.
void check_trajectory(const PoseSequence& poses, const char* name);

}  // namespace asanet::geometry
