"""Geometry core: SE(3)/Sim(3), trajectories, Umeyama alignment and odometry metrics.

A facade over the Eigen module ``asanet._geometry`` (C++17, pybind11, no torch). Inputs may be
numpy arrays, torch tensors or nested sequences; numpy is computed in float64 by Eigen.
``so3_exp``, ``pose_vector_to_matrix`` and ``invert_pose`` compute torch tensors in torch,
differentiably (the one home of these maps, for training too); the other functions compute
tensors with Eigen as well and refuse one that requires grad. Conventions are those
of docs/conventions.md: ``a_T_b`` maps frame-b points to frame a, trajectories are camera-to-world poses
``w_T_ci``, 6-vector poses are ``(rx, ry, rz, tx, ty, tz)``. Metrics follow docs/evaluation.md.

Example:
    >>> from asanet import geometry
    >>> gt = geometry.read_trajectory("poses/09.txt", "kitti").poses        # doctest: +SKIP
    >>> est = geometry.chain_relative_poses(predicted_next_T_current)        # doctest: +SKIP
    >>> geometry.odometry_metrics(gt, est, align="7dof")["t_err"]            # doctest: +SKIP
"""

from .alignment import (
    ALIGNMENTS,
    AlignedTrajectories,
    Similarity,
    align_scale,
    align_trajectories,
    apply_sim3,
    umeyama,
)
from .metrics import KITTI_SEGMENT_LENGTHS, KITTI_SEGMENT_STEP, odometry_metrics
from .poses import (
    chain_relative_poses,
    compose_poses,
    invert_pose,
    matrix_to_pose_vector,
    pose_vector_to_matrix,
    quaternion_to_rotation,
    relative_poses,
    rotation_to_quaternion,
    sim3_matrix,
    so3_exp,
    so3_log,
)
from .trajectory_io import (
    TRAJECTORY_FORMATS,
    Trajectory,
    associate_timestamps,
    associate_trajectories,
    detect_trajectory_format,
    read_trajectory,
    write_trajectory,
)

__all__ = [
    "ALIGNMENTS",
    "KITTI_SEGMENT_LENGTHS",
    "KITTI_SEGMENT_STEP",
    "TRAJECTORY_FORMATS",
    "AlignedTrajectories",
    "Similarity",
    "Trajectory",
    "align_scale",
    "align_trajectories",
    "apply_sim3",
    "associate_timestamps",
    "associate_trajectories",
    "chain_relative_poses",
    "compose_poses",
    "detect_trajectory_format",
    "invert_pose",
    "matrix_to_pose_vector",
    "odometry_metrics",
    "pose_vector_to_matrix",
    "quaternion_to_rotation",
    "read_trajectory",
    "relative_poses",
    "rotation_to_quaternion",
    "sim3_matrix",
    "so3_exp",
    "so3_log",
    "umeyama",
    "write_trajectory",
]
