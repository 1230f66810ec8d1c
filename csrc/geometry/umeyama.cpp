// Umeyama alignment on top of Eigen::umeyama, with the checks it lacks (see umeyama.h).
#include "umeyama.h"

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

namespace asanet::geometry {
namespace {

// A point set whose second-largest spread is below this fraction of the largest (in squared
// distance, so about 1e-7 in distance) is treated as collinear: the rotation about its line is
// then undetermined. Eigenvalues of the scatter matrix are accurate to ~1e-16 of the largest,
// so the threshold sits well above rounding noise.
constexpr double kCollinearRatio = 1e-14;

[[noreturn]] void fail(const std::string& message) { throw std::invalid_argument(message); }

// Scatter matrices of two point sets about their centroids, from one pass over the points:
// sum (x - mean_x)(x - mean_x)^T, sum (y - mean_y)(y - mean_y)^T and sum (y - mean_y)(x - mean_x)^T.
struct Scatter {
  Eigen::Matrix3d source;
  Eigen::Matrix3d target;
  Eigen::Matrix3d target_source;
};

Scatter centred_scatter(const Points& x, const Points& y) {
  const Eigen::Vector3d mean_x = x.rowwise().mean();
  const Eigen::Vector3d mean_y = y.rowwise().mean();
  Scatter scatter{Eigen::Matrix3d::Zero(), Eigen::Matrix3d::Zero(), Eigen::Matrix3d::Zero()};
  for (Eigen::Index i = 0; i < x.cols(); ++i) {
    const Eigen::Vector3d dx = x.col(i) - mean_x;
    const Eigen::Vector3d dy = y.col(i) - mean_y;
    scatter.source.noalias() += dx * dx.transpose();
    scatter.target.noalias() += dy * dy.transpose();
    scatter.target_source.noalias() += dy * dx.transpose();
  }
  return scatter;
}

// Coincident or collinear points leave the rotation undetermined.
void check_spread(const Eigen::Matrix3d& scatter, const char* name) {
  const Eigen::Vector3d eigenvalues =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(scatter, Eigen::EigenvaluesOnly).eigenvalues();
  if (!(eigenvalues[2] > 0.0)) {
    fail(std::string(name) + " points are coincident: a rotation cannot be determined");
  }
  if (eigenvalues[1] <= kCollinearRatio * eigenvalues[2]) {
    fail(std::string(name) + " points are collinear: the rotation about their line is undetermined");
  }
}

void check_finite_points(const Points& points, const char* name) {
  for (Eigen::Index i = 0; i < points.cols(); ++i) {
    if (!points.col(i).allFinite()) {
      std::ostringstream message;
      message << name << " point " << i << " is not finite (NaN or infinity)";
      fail(message.str());
    }
  }
}

}  // namespace

AlignmentMode parse_alignment_mode(const std::string& name) {
  if (name == "none") return AlignmentMode::kNone;
  if (name == "scale") return AlignmentMode::kScale;
  if (name == "6dof") return AlignmentMode::kSE3;
  if (name == "7dof") return AlignmentMode::kSim3;
  fail("align must be one of 'none', 'scale', '6dof', '7dof', got '" + name + "'");
}

Similarity align_points(const Points& source, const Points& target, AlignmentMode mode,
                        const char* source_name, const char* target_name) {
  if (source.cols() != target.cols()) {
    std::ostringstream message;
    message << source_name << " and " << target_name << " must have the same number of points, got "
            << source.cols() << " and " << target.cols();
    fail(message.str());
  }
  check_finite_points(source, source_name);
  check_finite_points(target, target_name);
  Similarity similarity;
  if (mode == AlignmentMode::kNone) return similarity;
  if (source.cols() < 3) {
    std::ostringstream message;
    message << "alignment needs at least 3 points, got " << source.cols();
    fail(message.str());
  }
  if (mode == AlignmentMode::kScale) {
    const double source_energy = source.squaredNorm();
    if (!(source_energy > 0.0)) {
      fail(std::string(source_name) + " points are all at the origin: the scale is undetermined");
    }
    similarity.scale = source.cwiseProduct(target).sum() / source_energy;
    return similarity;
  }
  const Scatter scatter = centred_scatter(source, target);
  check_spread(scatter.source, source_name);
  check_spread(scatter.target, target_name);
  // The rotation is unique only if the cross-covariance has rank >= 2 (Umeyama, lemma 1).
  const Eigen::Vector3d singular_values =
      Eigen::JacobiSVD<Eigen::Matrix3d>(scatter.target_source).singularValues();
  if (singular_values[1] <= 1e-12 * singular_values[0]) {
    fail(std::string("the cross-covariance of ") + source_name + " and " + target_name +
         " has rank < 2: the rotation is undetermined");
  }
  const bool with_scale = mode == AlignmentMode::kSim3;
  const Eigen::Matrix4d target_T_source = Eigen::umeyama(source, target, with_scale);
  const Eigen::Matrix3d scaled_rotation = target_T_source.topLeftCorner<3, 3>();
  // Eigen returns s R; every column of s R has norm s.
  similarity.scale = with_scale ? scaled_rotation.colwise().norm().mean() : 1.0;
  similarity.rotation = scaled_rotation / similarity.scale;
  similarity.translation = target_T_source.topRightCorner<3, 1>();
  if (!(similarity.scale > 0.0) || !std::isfinite(similarity.scale)) {
    fail("the aligned scale is not positive: the point sets are degenerate");
  }
  return similarity;
}

}  // namespace asanet::geometry
