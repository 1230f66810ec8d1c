// Visual-odometry metrics of SPEC §7: KITTI devkit segment errors, ATE and RPE.
#pragma once

#include "se3.h"
#include "umeyama.h"

#include <vector>

namespace asanet::geometry {

// Mean errors of the segments of one length.
struct LengthErrors {
  double length = 0.0;               // metres
  std::size_t segments = 0;          // segments of this length in the sequence
  double translation_error = 0.0;    // mean |t_E| / length (fraction, not %)
  double rotation_error = 0.0;       // mean angle(R_E) / length (rad / m)
};

struct OdometryMetrics {
  std::size_t segments = 0;          // all segments of all lengths
  double translation_error = 0.0;    // mean over all segments of |t_E| / length (NaN if none)
  double rotation_error = 0.0;       // mean over all segments of angle(R_E) / length, rad / m
  std::vector<LengthErrors> per_length;  // only lengths with at least one segment
  double ate = 0.0;                  // RMSE of aligned positions, metres
  double rpe_translation = 0.0;      // mean frame-to-frame |t_E|, metres
  double rpe_rotation = 0.0;         // mean frame-to-frame angle(R_E), radians
  Similarity alignment;              // the similarity applied to the estimate
};

// Both trajectories re-expressed relative to their first frame, then the estimate aligned to the
// ground truth on positions with `mode` (SPEC §7). Returns {gt, aligned estimate} and the
// similarity. Checks: same length, at least 3 poses, finite, rotation blocks are rotations.
struct AlignedTrajectories {
  Trajectory gt;
  Trajectory est;
  Similarity alignment;
};
AlignedTrajectories align_trajectories(const Trajectory& gt, const Trajectory& est, AlignmentMode mode);

// The metrics of SPEC §7 on the aligned trajectories. Segments follow the KITTI devkit: a segment
// starts every `step` frames; for each length L, its last frame is the first frame whose travelled
// ground-truth distance exceeds that of the first frame plus L (segments without one are
// skipped); E = inv(inv(P_f) P_l) inv(G_f) G_l; r = angle(R_E) / L, t = |t_E| / L.
OdometryMetrics odometry_metrics(const Trajectory& gt, const Trajectory& est, AlignmentMode mode,
                                 const std::vector<double>& lengths, std::size_t step);

// Checks that a trajectory has finite entries and rotation blocks; `name` appears in errors.
void check_trajectory(const Trajectory& trajectory, const char* name);

}  // namespace asanet::geometry
