"""Visual odometry of a model on a sequence (docs/evaluation.md, visual odometry).

The model's frame-to-frame motions are chained into a trajectory (``w_T_c0`` = identity), which
:func:`asanet.geometry.odometry_metrics` compares with the ground truth after a 7-DoF (Sim(3))
alignment: KITTI's segment errors, ATE and RPE. :func:`snippet_ate` adds the 5-frame ATE of
Monodepth2's ``evaluate_pose.py`` (SfMLearner's protocol), the number of most published tables.

Example:
    >>> import numpy as np
    >>> from asanet.geometry import pose_vector_to_matrix, relative_poses
    >>> gt = np.stack([pose_vector_to_matrix([0, 0, 0, 0, 0, float(i)]) for i in range(8)])
    >>> mean, std = snippet_ate(gt, relative_poses(gt) * 1.0)     # a perfect estimate
    >>> round(mean, 12), round(std, 12)
    (0.0, 0.0)
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

import numpy as np
import torch

from .._atomic import PathLike
from .model import InferenceModel, ProgressCallback

#: Frames per snippet of Monodepth2's / SfMLearner's ATE.
SNIPPET_LENGTH = 5


def _positions(motions: np.ndarray) -> np.ndarray:
    """Monodepth2's ``dump_xyz``: positions of ``cam_to_world = cam_to_world @ motion`` from the identity."""
    cam_to_world = np.eye(4)
    positions = [cam_to_world[:3, 3].copy()]
    for motion in motions:
        cam_to_world = cam_to_world @ motion
        positions.append(cam_to_world[:3, 3].copy())
    return np.array(positions)


def _snippet_rmse(gt_positions: np.ndarray, est_positions: np.ndarray) -> float:
    """Monodepth2's ``compute_ate``: first positions made equal, least-squares scale, then
    ``sqrt(sum |error|^2) / n`` (its formula, kept as published)."""
    est = est_positions + (gt_positions[0] - est_positions[0])[None]
    denominator = float(np.sum(est**2))
    scale = float(np.sum(gt_positions * est)) / denominator if denominator > 0 else 0.0
    error = est * scale - gt_positions
    return float(np.sqrt(np.sum(error**2)) / gt_positions.shape[0])


def snippet_ate(gt_w_T_c, est_next_T_current, length: int = SNIPPET_LENGTH) -> tuple[float, float]:
    """The mean and standard deviation of the ATE over ``length``-frame snippets (Monodepth2).

    For every start frame ``i`` the next ``length - 1`` motions of the estimate and of the
    ground truth are chained from the identity (snippets near the end are shorter, as in
    Monodepth2), the estimate's positions are shifted to the ground truth's first one and
    scaled by least squares, and the RMSE-like error ``sqrt(sum |e|^2) / n`` is taken.

    Args:
        gt_w_T_c: ``(N, 4, 4)`` or ``(N, 3, 4)`` ground-truth camera-to-world poses, metres.
        est_next_T_current: ``(N - 1, 4, 4)`` estimated motions ``c(i+1)_T_ci``.
        length: frames per snippet, at least 2.

    Returns:
        ``(mean, std)`` in metres (population std, as ``np.std``).

    Raises:
        ValueError: on shapes that do not match, fewer than 2 frames, or a bad ``length``.
    """
    from ..geometry import relative_poses

    gt = np.asarray(gt_w_T_c, dtype=np.float64)
    est = np.asarray(est_next_T_current, dtype=np.float64)
    if gt.ndim != 3 or gt.shape[1:] not in ((4, 4), (3, 4)) or gt.shape[0] < 2:
        raise ValueError(f"gt_w_T_c: expected shape (N, 4, 4) or (N, 3, 4) with N >= 2, got {gt.shape}")
    if est.shape != (gt.shape[0] - 1, 4, 4):
        raise ValueError(
            f"est_next_T_current: expected shape {(gt.shape[0] - 1, 4, 4)} (N - 1 motions), got {est.shape}"
        )
    if isinstance(length, bool) or not isinstance(length, int) or length < 2:
        raise ValueError(f"length: expected an int >= 2, got {length!r}")
    gt_motions = relative_poses(gt)  # c(i+1)_T_ci, Monodepth2's gt_local_poses
    errors = [
        _snippet_rmse(_positions(gt_motions[i : i + length - 1]), _positions(est[i : i + length - 1]))
        for i in range(len(gt_motions))
    ]
    return float(np.mean(errors)), float(np.std(errors))


def sequence_frames_and_poses(
    root: PathLike, sequence: str, camera: int = 2
) -> tuple[list[Path], Optional[np.ndarray]]:
    """The frame files of a KITTI-odometry-layout sequence and its camera poses (or None).

    The poses file holds camera 0's poses; they are moved to ``camera`` with the offset of its
    projection, as :class:`~asanet.data.KittiOdometryDataset` does.
    """
    from ..data.calibration import odometry_projection
    from ..data.kitti_odometry import camera_offset_pose, sequence_frames
    from ..geometry import read_trajectory

    root = Path(root)
    folder = root / "sequences" / sequence
    if not folder.is_dir():
        raise FileNotFoundError(f"sequence folder not found: {folder}")
    frames = sequence_frames(folder / f"image_{camera}")
    if len(frames) < 3:
        raise ValueError(f"{folder / f'image_{camera}'} has {len(frames)} frames; odometry needs at least 3")
    poses_path = root / "poses" / f"{sequence}.txt"
    if not poses_path.is_file():
        return frames, None
    poses = read_trajectory(poses_path).poses
    if len(poses) != len(frames):
        raise ValueError(f"{poses_path} has {len(poses)} poses but {folder} has {len(frames)} frames")
    return frames, poses @ camera_offset_pose(odometry_projection(folder / "calib.txt", camera))


def frame_tensors(paths, size):
    """Yields each frame as a ``(3, H, W)`` float tensor in ``[0, 1]`` at ``size`` ``(width, height)``."""
    from ..data.images import load_resized
    from ..data.snippets import to_tensor_image

    for path in paths:
        image, _ = load_resized(path, size)
        yield to_tensor_image(image)


def evaluate_odometry(
    model: InferenceModel,
    root: PathLike,
    sequence: Union[str, int],
    camera: int = 2,
    progress: Optional[ProgressCallback] = None,
) -> dict:
    """The model's visual odometry on one sequence of a KITTI-odometry-layout folder.

    Returns:
        ``{"sequence", "metrics": odometry_metrics(..., align="7dof") plus "ate_5frame" and
        "ate_5frame_std", "gt": (N, 4, 4), "est": (N, 4, 4)}`` (arrays as numpy, metres).

    Raises:
        FileNotFoundError / ValueError: no such sequence, too few frames, no poses file.
    """
    from ..geometry import odometry_metrics, relative_poses

    name = f"{sequence:02d}" if isinstance(sequence, int) else str(sequence)
    frames, gt = sequence_frames_and_poses(root, name, camera)
    if gt is None:
        raise FileNotFoundError(f"no ground-truth poses for sequence {name}: {Path(root) / 'poses' / f'{name}.txt'}")
    with torch.inference_mode():
        est = model.trajectory(frame_tensors(frames, model.size), progress=progress, total=len(frames))
    metrics = odometry_metrics(gt, est, align="7dof")
    mean, std = snippet_ate(gt, relative_poses(est))
    metrics.update({"ate_5frame": mean, "ate_5frame_std": std})
    return {"sequence": name, "metrics": metrics, "gt": gt, "est": est}


__all__ = ["SNIPPET_LENGTH", "evaluate_odometry", "frame_tensors", "sequence_frames_and_poses", "snippet_ate"]
