"""SE(3)/Sim(3) basics, batched (docs/conventions.md, poses and trajectories).

Conventions: ``a_T_b`` is the 4x4 (or top 3x4) transform mapping points in frame b to frame a,
``X_a = a_T_b X_b``. A 6-vector pose is ``(rx, ry, rz, tx, ty, tz)``: axis-angle rotation
(Rodrigues, ``R = exp([r]x)``, radians) then translation (metres), the transform ``[R | t]``.
A trajectory is a sequence of camera-to-world poses ``w_T_ci``. A Sim(3) transform is
``[s R | t]`` with ``s > 0``.

numpy arrays (and nested sequences) are computed in float64 with the Eigen module; a single item
(no batch dimension) gives a single result. :func:`so3_exp`, :func:`pose_vector_to_matrix` and
:func:`invert_pose` compute torch tensors in torch instead (:mod:`asanet.geometry._torch_poses`):
differentiably, in the tensor's dtype and on its device, with any leading batch dimensions;
that is what training uses. The other functions accept tensors too, but compute them in float64
with Eigen and give tensors back, so a tensor that requires grad raises ``TypeError`` there.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .._native import load_geometry_library
from .._validation import is_torch_tensor
from ._arrays import ArrayLike, batched, poses_batch, result_like

native = load_geometry_library()


def _single_or_batch(result: np.ndarray, had_batch: bool) -> np.ndarray:
    return result if had_batch else result[0]


def so3_exp(axis_angle: ArrayLike) -> Any:
    """Rotation matrices from axis-angle vectors, ``R = exp([r]x)`` (Rodrigues' formula).

    Stable near 0 (Taylor series below 1e-3 rad) and for any angle.

    Args:
        axis_angle: ``(3,)`` or ``(N, 3)`` axis times angle, radians (numpy: float64 through
            Eigen); or a torch tensor ``(..., 3)``, computed in torch, differentiably.

    Returns:
        ``(3, 3)`` or ``(N, 3, 3)`` rotations (``(..., 3, 3)`` for a tensor).

    Example:
        >>> so3_exp([0.0, 0.0, np.pi / 2]).round(6)[0]
        array([ 0., -1.,  0.])
        >>> import torch
        >>> so3_exp(torch.tensor([0.0, 0.0, 0.5], requires_grad=True)).requires_grad
        True
    """
    if is_torch_tensor(axis_angle):
        from ._torch_poses import so3_exp as torch_so3_exp

        return torch_so3_exp(axis_angle)
    array, had_batch = batched("axis_angle", axis_angle, (3,), "(axis-angle vectors)")
    return result_like(axis_angle)(_single_or_batch(native.so3_exp(array), had_batch))


def so3_log(rotation: ArrayLike) -> Any:
    """Axis-angle vectors of rotation matrices, ``r = log(R)^v`` with ``|r|`` in ``[0, pi]``.

    Computed through the unit quaternion (Shepperd's method), so exact near ``pi`` too. At exactly
    ``pi`` the sign of the axis is arbitrary (both describe the same rotation).

    Args:
        rotation: ``(3, 3)`` or ``(N, 3, 3)`` rotations (orthonormal to 1e-4, det > 0).

    Returns:
        ``(3,)`` or ``(N, 3)`` axis-angle vectors, radians.
    """
    array, had_batch = batched("rotation", rotation, (3, 3), "(rotation matrices)")
    return result_like(rotation)(_single_or_batch(native.so3_log(array), had_batch))


def pose_vector_to_matrix(pose_vector: ArrayLike) -> Any:
    """``(rx, ry, rz, tx, ty, tz)`` -> ``[exp([r]x) | t]`` as 4x4 (docs/conventions.md, poses).

    numpy input goes through the Eigen module in float64; a torch tensor is computed in torch,
    differentiably, in its dtype and on its device (MotionNet's pose vectors, for training).

    Args:
        pose_vector: ``(6,)`` or ``(N, 6)``, or a tensor ``(..., 6)``; rotation in radians,
            translation in metres.

    Returns:
        ``(4, 4)`` or ``(N, 4, 4)`` rigid transforms (``(..., 4, 4)`` for a tensor), last row
        ``(0, 0, 0, 1)``.

    Example:
        >>> import torch
        >>> pose_vector_to_matrix(torch.tensor([[0.0, 0.0, 0.0, 1.0, 2.0, 3.0]]))[0, :3, 3].tolist()
        [1.0, 2.0, 3.0]
    """
    if is_torch_tensor(pose_vector):
        from ._torch_poses import pose_vector_to_matrix as torch_pose_vector_to_matrix

        return torch_pose_vector_to_matrix(pose_vector)
    array, had_batch = batched("pose_vector", pose_vector, (6,), "(rx, ry, rz, tx, ty, tz)")
    return result_like(pose_vector)(_single_or_batch(native.pose_vectors_to_matrices(array), had_batch))


def matrix_to_pose_vector(a_T_b: ArrayLike) -> Any:
    """``[R | t]`` -> ``(log(R)^v, t)``, the inverse of :func:`pose_vector_to_matrix`.

    Args:
        a_T_b: ``(4, 4)``, ``(3, 4)``, ``(N, 4, 4)`` or ``(N, 3, 4)`` rigid transforms.

    Returns:
        ``(6,)`` or ``(N, 6)`` pose vectors with ``|r|`` in ``[0, pi]``.
    """
    array, had_batch = poses_batch("a_T_b", a_T_b)
    return result_like(a_T_b)(_single_or_batch(native.matrices_to_pose_vectors(array), had_batch))


def quaternion_to_rotation(quaternion: ArrayLike) -> Any:
    """Rotation matrices from quaternions in TUM order ``(qx, qy, qz, qw)``, normalised first.

    Args:
        quaternion: ``(4,)`` or ``(N, 4)``, non-zero.

    Returns:
        ``(3, 3)`` or ``(N, 3, 3)`` rotations.
    """
    array, had_batch = batched("quaternion", quaternion, (4,), "(qx, qy, qz, qw)")
    return result_like(quaternion)(_single_or_batch(native.quaternions_to_rotations(array), had_batch))


def rotation_to_quaternion(rotation: ArrayLike) -> Any:
    """Unit quaternions ``(qx, qy, qz, qw)`` with ``qw >= 0`` of rotation matrices.

    Args:
        rotation: ``(3, 3)`` or ``(N, 3, 3)`` rotations.

    Returns:
        ``(4,)`` or ``(N, 4)``.
    """
    array, had_batch = batched("rotation", rotation, (3, 3), "(rotation matrices)")
    return result_like(rotation)(_single_or_batch(native.rotations_to_quaternions(array), had_batch))


def invert_pose(a_T_b: ArrayLike) -> Any:
    """``b_T_a = inv(a_T_b)``: ``[A^-1 | -A^-1 t]`` for numpy, ``[R^T | -R^T t]`` for tensors.

    numpy input: SE(3) or Sim(3), float64 through Eigen; the 3x3 block is inverted exactly (not
    transposed), as the KITTI devkit does, so rotations printed with few digits invert
    consistently. A torch tensor holds rigid transforms and is inverted in torch, differentiably
    (the rotation block transposed), in its dtype and on its device.

    Args:
        a_T_b: ``(4, 4)``, ``(3, 4)``, ``(N, 4, 4)`` or ``(N, 3, 4)``; a tensor ``(..., 4, 4)`` or
            ``(..., 3, 4)``.

    Returns:
        ``(4, 4)`` or ``(N, 4, 4)`` (``(..., 4, 4)`` for a tensor).
    """
    if is_torch_tensor(a_T_b):
        from ._torch_poses import invert_pose as torch_invert_pose

        return torch_invert_pose(a_T_b)
    array, had_batch = poses_batch("a_T_b", a_T_b)
    return result_like(a_T_b)(_single_or_batch(native.invert_poses(array), had_batch))


def compose_poses(a_T_b: ArrayLike, b_T_c: ArrayLike) -> Any:
    """``a_T_c = a_T_b b_T_c``, batched; a single pose on either side applies to every item.

    Args:
        a_T_b: ``(4, 4)``/``(3, 4)`` or ``(N, 4, 4)``/``(N, 3, 4)``.
        b_T_c: the same shapes, ``N`` equal to ``a_T_b``'s or 1.

    Returns:
        ``(4, 4)`` if both are single poses, else ``(N, 4, 4)``.
    """
    left, left_batch = poses_batch("a_T_b", a_T_b)
    right, right_batch = poses_batch("b_T_c", b_T_c)
    composed = native.compose_poses(left, right)
    return result_like(a_T_b)(_single_or_batch(composed, left_batch or right_batch))


def relative_poses(w_T_c: ArrayLike) -> Any:
    """Frame-to-frame motions of a trajectory, as MotionNet predicts them (docs/conventions.md, trajectories).

    ``c(i+1)_T_ci = inv(w_T_c(i+1)) w_T_ci`` maps points of frame i into frame i+1 (the
    ``src_T_tgt`` of the pair with target i and source i+1).

    Args:
        w_T_c: ``(N, 4, 4)`` or ``(N, 3, 4)`` camera-to-world poses, ``N >= 2``.

    Returns:
        ``(N-1, 4, 4)``.
    """
    array, _ = poses_batch("w_T_c", w_T_c)
    return result_like(w_T_c)(native.relative_poses(array))


def chain_relative_poses(next_T_current: ArrayLike, w_T_c0: Optional[ArrayLike] = None) -> Any:
    """Camera-to-world poses from frame-to-frame predictions (docs/conventions.md, trajectories).

    ``w_T_c(i+1) = w_T_ci inv(c(i+1)_T_ci)``, starting from ``w_T_c0`` (identity by default).
    The inverse of :func:`relative_poses`.

    Args:
        next_T_current: ``(M, 4, 4)`` or ``(M, 3, 4)`` motions ``c(i+1)_T_ci`` (``M >= 0``).
        w_T_c0: ``(4, 4)`` or ``(3, 4)`` pose of the first camera, or None for the identity.

    Returns:
        ``(M+1, 4, 4)`` trajectory ``w_T_ci``.

    Example:
        >>> motions = pose_vector_to_matrix([[0, 0, 0, 0, 0, -1.0]] * 3)  # moving 1 m forward
        >>> chain_relative_poses(motions)[:, 2, 3]
        array([0., 1., 2., 3.])
    """
    motions, _ = poses_batch("next_T_current", next_T_current)
    first = np.eye(4)[None] if w_T_c0 is None else poses_batch("w_T_c0", w_T_c0)[0]
    if first.shape[0] != 1:
        raise ValueError(f"w_T_c0 must be a single pose (4, 4) or (3, 4), got shape {first.shape}")
    return result_like(next_T_current)(native.chain_relative_poses(motions, first))


def sim3_matrix(scale: float, rotation: ArrayLike, translation: ArrayLike) -> np.ndarray:
    """The 4x4 Sim(3) matrix ``[s R | t]`` of a similarity ``X -> s R X + t``.

    Args:
        scale: ``s > 0``.
        rotation: ``(3, 3)`` rotation.
        translation: ``(3,)``.

    Returns:
        ``(4, 4)`` float64.
    """
    rotation_array, _ = batched("rotation", rotation, (3, 3), "(rotation matrix)")
    translation_array, _ = batched("translation", translation, (3,), "(translation vector)")
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be positive and finite, got {scale}")
    matrix = np.eye(4)
    matrix[:3, :3] = scale * rotation_array[0]
    matrix[:3, 3] = translation_array[0]
    return matrix
