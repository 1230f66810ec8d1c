// Least-squares alignment of point sets (Umeyama 1991) with the degenerate cases rejected.
//
// Given source points x_i and target points y_i (3 x N, one point per column), finds the
// similarity minimising sum_i |y_i - (s R x_i + t)|^2:
//   kSim3  (7-DoF): s, R, t   (Eigen::umeyama with scaling)
//   kSE3   (6-DoF): R, t, s = 1
//   kScale (1-DoF): s only, R = I, t = 0: s = sum y_i.x_i / sum |x_i|^2 (both sets expressed
//                   relative to a common origin, as trajectories are after docs/evaluation.md's
//                   re-expression relative to the first frame; Monodepth2's snippet scaling).
// Errors (std::invalid_argument, a ValueError in Python) name the failing condition.
#pragma once

#include "se3.h"

#include <Eigen/Core>

#include <string>

namespace asanet::geometry {

enum class AlignmentMode { kNone, kScale, kSE3, kSim3 };

using Points = Eigen::Matrix<double, 3, Eigen::Dynamic>;

// source_name and target_name name the inputs in error messages.
Similarity align_points(const Points& source, const Points& target, AlignmentMode mode,
                        const char* source_name = "source", const char* target_name = "target");

// Parses "none", "scale", "6dof", "7dof"; anything else raises std::invalid_argument.
AlignmentMode parse_alignment_mode(const std::string& name);

}  // namespace asanet::geometry
