// pybind11 bindings of asanet._geometry: numpy float64 arrays in and out, never torch.
//
// The Python facade asanet.geometry converts its inputs (numpy arrays or torch tensors) to
// C-contiguous float64 arrays and calls these functions; they check shapes and values again so
// that no input can crash the process. Errors are std::invalid_argument, i.e. ValueError.
#include "odometry_metrics.h"
#include "se3.h"
#include "umeyama.h"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>
#include <tuple>

namespace py = pybind11;
using namespace asanet::geometry;

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;
using RowMatrix4 = Eigen::Matrix<double, 4, 4, Eigen::RowMajor>;
using RowMatrix3 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;
using RowMatrix34 = Eigen::Matrix<double, 3, 4, Eigen::RowMajor>;

[[noreturn]] void fail(const std::string& message) { throw std::invalid_argument(message); }

std::string shape_of(const Array& array) {
  std::ostringstream text;
  text << "(";
  for (py::ssize_t d = 0; d < array.ndim(); ++d) text << (d ? ", " : "") << array.shape(d);
  text << (array.ndim() == 1 ? ",)" : ")");
  return text.str();
}

// Checks the shape (N, trailing...) and returns N.
py::ssize_t batch_size(const Array& array, const char* name, std::initializer_list<py::ssize_t> trailing,
                       const char* expected) {
  bool ok = array.ndim() == static_cast<py::ssize_t>(trailing.size()) + 1;
  py::ssize_t d = 1;
  for (py::ssize_t size : trailing) {
    if (!ok) break;
    ok = array.shape(d++) == size;
  }
  if (!ok) fail(std::string(name) + " must have shape " + expected + ", got " + shape_of(array));
  return array.shape(0);
}

void check_finite(const Array& array, const char* name, py::ssize_t items) {
  const py::ssize_t per_item = std::max<py::ssize_t>(1, items ? array.size() / items : 1);
  const double* data = array.data();
  for (py::ssize_t i = 0; i < array.size(); ++i) {
    if (!std::isfinite(data[i])) {
      std::ostringstream message;
      message << name << " entry " << i / per_item << " is not finite (NaN or infinity)";
      fail(message.str());
    }
  }
}

// (N, 4, 4) or (N, 3, 4) poses viewed in place. A 4x4 bottom row must be (0, 0, 0, 1); the
// [R | t] part is checked by the caller (check_trajectory, or the finite check of
// trajectory_from_array).
PoseSequence pose_sequence_from_array(const Array& array, const char* name) {
  const bool square = array.ndim() == 3 && array.shape(1) == 4 && array.shape(2) == 4;
  const bool compact = array.ndim() == 3 && array.shape(1) == 3 && array.shape(2) == 4;
  if (!square && !compact) fail(std::string(name) + " must have shape (N, 4, 4) or (N, 3, 4), got " + shape_of(array));
  const py::ssize_t count = array.shape(0);
  const double* data = array.data();
  if (square) {
    for (py::ssize_t i = 0; i < count; ++i) {
      const double* bottom = data + 16 * i + 12;
      if (bottom[0] != 0.0 || bottom[1] != 0.0 || bottom[2] != 0.0 || bottom[3] != 1.0) {
        std::ostringstream message;
        if (!std::isfinite(bottom[0] + bottom[1] + bottom[2] + bottom[3])) {
          message << name << " pose " << i << " is not finite (NaN or infinity)";
          fail(message.str());
        }
        message << name << " pose " << i << " has bottom row (" << bottom[0] << ", " << bottom[1] << ", "
                << bottom[2] << ", " << bottom[3] << "); a rigid or similarity transform has (0, 0, 0, 1)";
        fail(message.str());
      }
    }
  }
  return PoseSequence(data, static_cast<std::size_t>(count), square ? 16 : 12);
}

Trajectory trajectory_from_array(const Array& array, const char* name) {
  const PoseSequence poses = pose_sequence_from_array(array, name);
  check_finite(array, name, array.shape(0));
  Trajectory trajectory;
  trajectory.reserve(poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) trajectory.push_back(poses[i]);
  return trajectory;
}

Array array_from_trajectory(const Trajectory& trajectory) {
  Array array({static_cast<py::ssize_t>(trajectory.size()), py::ssize_t{4}, py::ssize_t{4}});
  double* data = array.mutable_data();
  for (std::size_t i = 0; i < trajectory.size(); ++i) {
    Eigen::Map<RowMatrix4> pose(data + 16 * i);
    pose.topRows<3>() = trajectory[i].matrix();
    pose.row(3) << 0.0, 0.0, 0.0, 1.0;
  }
  return array;
}

void check_rotations(const Array& rotations, const char* name) {
  const py::ssize_t count = rotations.shape(0);
  for (py::ssize_t i = 0; i < count; ++i) {
    const Eigen::Matrix3d rotation = Eigen::Map<const RowMatrix3>(rotations.data() + 9 * i);
    if (!is_rotation(rotation)) {
      std::ostringstream message;
      message << name << " entry " << i << " is not a rotation (max|R^T R - I| = " << orthonormality_error(rotation)
              << ", det = " << rotation.determinant() << ")";
      fail(message.str());
    }
  }
}

// Checks an (N, 3, 3) array of finite rotations; returns N.
py::ssize_t checked_rotation_batch(const Array& rotations) {
  const py::ssize_t count = batch_size(rotations, "rotation", {3, 3}, "(N, 3, 3)");
  check_finite(rotations, "rotation", count);
  check_rotations(rotations, "rotation");
  return count;
}

Points points_from_array(const Array& array, const char* name) {
  const py::ssize_t count = batch_size(array, name, {3}, "(N, 3)");
  // Row-major (N, 3) has the memory layout of column-major (3, N).
  return Eigen::Map<const Points>(array.data(), 3, count);
}

py::tuple similarity_tuple(const Similarity& similarity) {
  Array rotation({py::ssize_t{3}, py::ssize_t{3}});
  Eigen::Map<RowMatrix3>(rotation.mutable_data()) = similarity.rotation;
  Array translation({py::ssize_t{3}});
  Eigen::Map<Eigen::Vector3d>(translation.mutable_data()) = similarity.translation;
  return py::make_tuple(similarity.scale, rotation, translation);
}

Similarity similarity_from(double scale, const Array& rotation, const Array& translation) {
  if (!(scale > 0.0) || !std::isfinite(scale)) fail("scale must be positive and finite, got " + std::to_string(scale));
  if (rotation.ndim() != 2 || rotation.shape(0) != 3 || rotation.shape(1) != 3) {
    fail("R must have shape (3, 3), got " + shape_of(rotation));
  }
  if (translation.ndim() != 1 || translation.shape(0) != 3) fail("t must have shape (3,), got " + shape_of(translation));
  Similarity similarity;
  similarity.scale = scale;
  similarity.rotation = Eigen::Map<const RowMatrix3>(rotation.data());
  similarity.translation = Eigen::Map<const Eigen::Vector3d>(translation.data());
  if (!is_rotation(similarity.rotation)) fail("R is not a rotation (max|R^T R - I| > 1e-4 or det <= 0, or not finite)");
  if (!similarity.translation.allFinite()) fail("t is not finite (NaN or infinity)");
  return similarity;
}

// ---- bound functions ------------------------------------------------------------------------

Array so3_exp(const Array& axis_angles) {
  const py::ssize_t count = batch_size(axis_angles, "axis_angle", {3}, "(N, 3)");
  check_finite(axis_angles, "axis_angle", count);
  Array rotations({count, py::ssize_t{3}, py::ssize_t{3}});
  const double* in = axis_angles.data();
  double* out = rotations.mutable_data();
  py::gil_scoped_release release;
  for (py::ssize_t i = 0; i < count; ++i) {
    Eigen::Map<RowMatrix3>(out + 9 * i) = rotation_from_axis_angle(Eigen::Map<const Eigen::Vector3d>(in + 3 * i));
  }
  return rotations;
}

Array so3_log(const Array& rotations) {
  const py::ssize_t count = checked_rotation_batch(rotations);
  Array axis_angles({count, py::ssize_t{3}});
  const double* in = rotations.data();
  double* out = axis_angles.mutable_data();
  py::gil_scoped_release release;
  for (py::ssize_t i = 0; i < count; ++i) {
    Eigen::Map<Eigen::Vector3d>(out + 3 * i) = axis_angle_from_rotation(Eigen::Map<const RowMatrix3>(in + 9 * i));
  }
  return axis_angles;
}

Array pose_vectors_to_matrices(const Array& pose_vectors) {
  const py::ssize_t count = batch_size(pose_vectors, "pose_vector", {6}, "(N, 6)");
  check_finite(pose_vectors, "pose_vector", count);
  Trajectory poses(static_cast<std::size_t>(count));
  {
    py::gil_scoped_release release;
    for (py::ssize_t i = 0; i < count; ++i) {
      poses[static_cast<std::size_t>(i)] =
          transform_from_pose_vector(Eigen::Map<const Eigen::Matrix<double, 6, 1>>(pose_vectors.data() + 6 * i));
    }
  }
  return array_from_trajectory(poses);
}

Array matrices_to_pose_vectors(const Array& matrices) {
  const Trajectory poses = trajectory_from_array(matrices, "a_T_b");
  for (std::size_t i = 0; i < poses.size(); ++i) {
    if (!is_rotation(poses[i].linear())) {
      std::ostringstream message;
      message << "a_T_b pose " << i << " has a rotation block that is not a rotation (max|R^T R - I| = "
              << orthonormality_error(poses[i].linear()) << ", det = " << poses[i].linear().determinant() << ")";
      fail(message.str());
    }
  }
  Array pose_vectors({static_cast<py::ssize_t>(poses.size()), py::ssize_t{6}});
  double* out = pose_vectors.mutable_data();
  py::gil_scoped_release release;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    Eigen::Map<Eigen::Matrix<double, 6, 1>>(out + 6 * i) = pose_vector_from_transform(poses[i]);
  }
  return pose_vectors;
}

Array quaternions_to_rotations(const Array& quaternions) {
  const py::ssize_t count = batch_size(quaternions, "quaternion", {4}, "(N, 4) as (qx, qy, qz, qw)");
  check_finite(quaternions, "quaternion", count);
  Array rotations({count, py::ssize_t{3}, py::ssize_t{3}});
  for (py::ssize_t i = 0; i < count; ++i) {
    // Eigen's coefficient order is (x, y, z, w), the TUM order.
    Eigen::Quaterniond q(Eigen::Map<const Eigen::Vector4d>(quaternions.data() + 4 * i));
    const double norm = q.norm();
    if (!(norm > 1e-6)) {
      std::ostringstream message;
      message << "quaternion entry " << i << " has norm " << norm << "; a rotation needs a non-zero quaternion";
      fail(message.str());
    }
    q.coeffs() /= norm;
    Eigen::Map<RowMatrix3>(rotations.mutable_data() + 9 * i) = q.toRotationMatrix();
  }
  return rotations;
}

Array rotations_to_quaternions(const Array& rotations) {
  const py::ssize_t count = checked_rotation_batch(rotations);
  Array quaternions({count, py::ssize_t{4}});
  for (py::ssize_t i = 0; i < count; ++i) {
    const Eigen::Quaterniond q = canonical_quaternion(Eigen::Map<const RowMatrix3>(rotations.data() + 9 * i));
    Eigen::Map<Eigen::Vector4d>(quaternions.mutable_data() + 4 * i) = q.coeffs();
  }
  return quaternions;
}

Array invert_poses(const Array& a_T_b) {
  Trajectory poses = trajectory_from_array(a_T_b, "a_T_b");
  for (std::size_t i = 0; i < poses.size(); ++i) {
    if (!(std::abs(poses[i].linear().determinant()) > 0.0)) {
      std::ostringstream message;
      message << "a_T_b pose " << i << " is singular (det of its 3x3 block is 0) and cannot be inverted";
      fail(message.str());
    }
  }
  {
    py::gil_scoped_release release;
    for (Transform& pose : poses) pose = invert(pose);
  }
  return array_from_trajectory(poses);
}

Array compose_poses(const Array& a_T_b, const Array& b_T_c) {
  const Trajectory left = trajectory_from_array(a_T_b, "a_T_b");
  const Trajectory right = trajectory_from_array(b_T_c, "b_T_c");
  if (left.size() != right.size() && left.size() != 1 && right.size() != 1) {
    std::ostringstream message;
    message << "a_T_b and b_T_c must have the same number of poses (or one of them 1), got " << left.size()
            << " and " << right.size();
    fail(message.str());
  }
  const std::size_t count = std::max(left.size(), right.size());
  Trajectory composed(count);
  {
    py::gil_scoped_release release;
    for (std::size_t i = 0; i < count; ++i) {
      composed[i] = compose(left[left.size() == 1 ? 0 : i], right[right.size() == 1 ? 0 : i]);
    }
  }
  return array_from_trajectory(composed);
}

Array relative_poses_binding(const Array& w_T_c) {
  const Trajectory trajectory = trajectory_from_array(w_T_c, "w_T_c");
  if (trajectory.size() < 2) fail("w_T_c needs at least 2 poses for relative poses, got " + std::to_string(trajectory.size()));
  Trajectory relative;
  {
    py::gil_scoped_release release;
    relative = relative_poses(trajectory);
  }
  return array_from_trajectory(relative);
}

Array chain_relative_poses_binding(const Array& next_T_current, const Array& w_T_c0) {
  const Trajectory motions = trajectory_from_array(next_T_current, "next_T_current");
  const Trajectory first = trajectory_from_array(w_T_c0, "w_T_c0");
  if (first.size() != 1) fail("w_T_c0 must hold exactly one pose, got " + std::to_string(first.size()));
  Trajectory chained;
  {
    py::gil_scoped_release release;
    chained = chain_relative_poses(motions, first.front());
  }
  return array_from_trajectory(chained);
}

py::tuple umeyama_binding(const Array& source, const Array& target, const std::string& mode) {
  const AlignmentMode alignment_mode = parse_alignment_mode(mode);
  const Points source_points = points_from_array(source, "source");
  const Points target_points = points_from_array(target, "target");
  Similarity similarity;
  {
    py::gil_scoped_release release;
    similarity = align_points(source_points, target_points, alignment_mode);
  }
  return similarity_tuple(similarity);
}

Array apply_similarity_binding(const Array& w_T_c, double scale, const Array& rotation, const Array& translation) {
  const Similarity similarity = similarity_from(scale, rotation, translation);
  const Trajectory trajectory = trajectory_from_array(w_T_c, "w_T_c");
  return array_from_trajectory(apply_similarity(similarity, trajectory));
}

py::tuple align_trajectories_binding(const Array& gt, const Array& est, const std::string& mode) {
  const AlignmentMode alignment_mode = parse_alignment_mode(mode);
  const PoseSequence gt_poses = pose_sequence_from_array(gt, "gt");
  const PoseSequence est_poses = pose_sequence_from_array(est, "est");
  Trajectory gt_relative, est_aligned;
  Similarity similarity;
  {
    py::gil_scoped_release release;
    const TrajectoryAlignment aligned = align_trajectories(gt_poses, est_poses, alignment_mode);
    gt_relative = map_poses(aligned.gt_map, gt_poses);
    est_aligned = map_poses(aligned.est_map, est_poses);
    similarity = aligned.alignment;
  }
  return py::make_tuple(array_from_trajectory(gt_relative), array_from_trajectory(est_aligned),
                        similarity_tuple(similarity));
}

py::dict odometry_metrics_binding(const Array& gt, const Array& est, const std::string& mode,
                                  const std::vector<double>& lengths, long long step) {
  if (step < 1) fail("step must be at least 1 frame, got " + std::to_string(step));
  const AlignmentMode alignment_mode = parse_alignment_mode(mode);
  const PoseSequence gt_poses = pose_sequence_from_array(gt, "gt");
  const PoseSequence est_poses = pose_sequence_from_array(est, "est");
  OdometryMetrics metrics;
  {
    py::gil_scoped_release release;
    metrics = odometry_metrics(gt_poses, est_poses, alignment_mode, lengths, static_cast<std::size_t>(step));
  }
  py::list per_length;
  for (const LengthErrors& errors : metrics.per_length) {
    py::dict entry;
    entry["length"] = errors.length;
    entry["segments"] = errors.segments;
    entry["translation_error"] = errors.translation_error;
    entry["rotation_error"] = errors.rotation_error;
    per_length.append(entry);
  }
  py::dict result;
  result["segments"] = metrics.segments;
  result["translation_error"] = metrics.translation_error;
  result["rotation_error"] = metrics.rotation_error;
  result["per_length"] = per_length;
  result["ate"] = metrics.ate;
  result["rpe_translation"] = metrics.rpe_translation;
  result["rpe_rotation"] = metrics.rpe_rotation;
  result["alignment"] = similarity_tuple(metrics.alignment);
  return result;
}

}  // namespace

PYBIND11_MODULE(_geometry, m) {
  m.doc() =
      "Eigen core of asanet.geometry: SE(3)/Sim(3), Umeyama alignment and odometry metrics. "
      "float64 numpy arrays in and out; use the asanet.geometry facade, which documents each function.";
  m.def("so3_exp", &so3_exp, py::arg("axis_angle"), "(N, 3) axis-angle -> (N, 3, 3) rotations (Rodrigues).");
  m.def("so3_log", &so3_log, py::arg("rotation"), "(N, 3, 3) rotations -> (N, 3) axis-angle, |r| in [0, pi].");
  m.def("pose_vectors_to_matrices", &pose_vectors_to_matrices, py::arg("pose_vector"),
        "(N, 6) (rx, ry, rz, tx, ty, tz) -> (N, 4, 4).");
  m.def("matrices_to_pose_vectors", &matrices_to_pose_vectors, py::arg("a_T_b"),
        "(N, 4, 4) or (N, 3, 4) rigid transforms -> (N, 6).");
  m.def("quaternions_to_rotations", &quaternions_to_rotations, py::arg("quaternion"),
        "(N, 4) (qx, qy, qz, qw), normalised first -> (N, 3, 3).");
  m.def("rotations_to_quaternions", &rotations_to_quaternions, py::arg("rotation"),
        "(N, 3, 3) -> (N, 4) unit (qx, qy, qz, qw) with qw >= 0.");
  m.def("invert_poses", &invert_poses, py::arg("a_T_b"), "(N, 4, 4) or (N, 3, 4) -> (N, 4, 4) b_T_a.");
  m.def("compose_poses", &compose_poses, py::arg("a_T_b"), py::arg("b_T_c"), "a_T_b b_T_c -> (N, 4, 4) a_T_c.");
  m.def("relative_poses", &relative_poses_binding, py::arg("w_T_c"),
        "(N, 4, 4) w_T_ci -> (N-1, 4, 4) c(i+1)_T_ci = inv(w_T_c(i+1)) w_T_ci.");
  m.def("chain_relative_poses", &chain_relative_poses_binding, py::arg("next_T_current"), py::arg("w_T_c0"),
        "(N-1, 4, 4) c(i+1)_T_ci and (1, 4, 4) w_T_c0 -> (N, 4, 4) w_T_ci.");
  m.def("umeyama", &umeyama_binding, py::arg("source"), py::arg("target"), py::arg("mode"),
        "(N, 3) source, (N, 3) target, mode none|scale|6dof|7dof -> (scale, R (3, 3), t (3,)).");
  m.def("apply_similarity", &apply_similarity_binding, py::arg("w_T_c"), py::arg("scale"), py::arg("R"),
        py::arg("t"), "Poses moved by X -> s R X + t: [R R_i | s R t_i + t].");
  m.def("align_trajectories", &align_trajectories_binding, py::arg("gt"), py::arg("est"), py::arg("mode"),
        "-> (gt relative to its first frame, est relative and aligned, (scale, R, t)).");
  m.def("odometry_metrics", &odometry_metrics_binding, py::arg("gt"), py::arg("est"), py::arg("mode"),
        py::arg("lengths"), py::arg("step"),
        "The visual-odometry metrics of docs/evaluation.md as a dict of raw values (fractions, radians).");
}
