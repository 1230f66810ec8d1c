"""The camera of the user's frames against the one the networks were trained on.

DepthNet and MotionNet take no intrinsics: they learn the camera of their training data, at the
network input. Frames of another camera still run, but a different focal length at the network
input (after the resize to the network size) changes the depth and the motion the networks read
from the same pixels. So the commands that run a model on the user's frames (``asanet predict``,
``asanet odometry``) rescale the given K to the network input (docs/conventions.md, intrinsics),
compare it with the training camera recorded in the checkpoint, and warn where they differ by
more than :data:`CAMERA_TOLERANCE`; :func:`training_view_crop` gives the crop of the frames whose
resize matches the training focal lengths and principal point where the frames see wider.

Example:
    >>> import numpy as np
    >>> K = np.array([[700.0, 0, 620.5], [0, 700.0, 187.5], [0, 0, 1]])
    >>> check = check_camera(K, (1242, 375), (640, 192), trained=None)
    >>> [round(float(v), 2) for v in check.network_K[0]]  # cx' = (620.5 + 0.5) * 640 / 1242 - 0.5
    [360.71, 0.0, 319.5]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from ..data.snippets import field_of_view
from ..data.transforms import scale_intrinsics

#: A focal length, field of view or aspect ratio more than this far (relative) from the training
#: camera's draws a warning.
CAMERA_TOLERANCE = 0.05


def _relative_difference(value: float, reference: float) -> float:
    return abs(value - reference) / abs(reference)


def _describe(K: np.ndarray, size: Sequence[int]) -> str:
    horizontal, vertical = field_of_view(K, size)
    return f"{horizontal:.1f}x{vertical:.1f} deg (fx {K[0, 0]:.1f}, fy {K[1, 1]:.1f} px at the network input)"


@dataclass
class CameraCheck:
    """What :func:`check_camera` found.

    Attributes:
        image_size: ``(W0, H0)`` of the user's frames.
        network_size: ``(W, H)`` of the network input.
        K: ``(3, 3)`` intrinsics of the frames, or None where not given.
        network_K: ``K`` rescaled to the network input, or None.
        trained: the training camera of the checkpoint, or None where it has none.
        warnings: one sentence per difference.
    """

    image_size: tuple
    network_size: tuple
    K: Optional[np.ndarray]
    network_K: Optional[np.ndarray]
    trained: Optional[dict]
    warnings: list = field(default_factory=list)

    def as_dict(self) -> dict:
        """JSON-ready: sizes, matrices as lists, fields of view, warnings."""
        result = {"image_size": list(self.image_size), "network_size": list(self.network_size),
                  "intrinsics": None if self.K is None else self.K.tolist(),
                  "network_intrinsics": None if self.network_K is None else self.network_K.tolist(),
                  "trained_camera": self.trained, "camera_warnings": list(self.warnings)}
        if self.network_K is not None:
            result["field_of_view_deg"] = list(field_of_view(self.network_K, self.network_size))
        return result


def check_camera(
    K: Optional[np.ndarray], image_size: Sequence[int], network_size: Sequence[int], trained: Optional[dict]
) -> CameraCheck:
    """Rescales ``K`` to the network input and compares frames and camera with the training ones.

    Args:
        K: ``(3, 3)`` intrinsics of the frames, pixels, or None (only the sizes are checked).
        image_size: ``(W0, H0)`` of the frames.
        network_size: ``(W, H)`` of the network input.
        trained: the checkpoint's training camera (``InferenceModel.camera``), or None.

    Returns:
        A :class:`CameraCheck`; ``warnings`` names each difference: frames smaller than the
        network input (upsampled); without ``K``, another aspect ratio than the training frames'
        (stretched differently); with ``K``, focal lengths at the network input off the training
        ones.
    """
    image_size, network_size = tuple(int(v) for v in image_size), tuple(int(v) for v in network_size)
    network_K = None if K is None else scale_intrinsics(K, image_size, network_size)
    check = CameraCheck(image_size, network_size, K, network_K, trained)
    (width, height), (net_width, net_height) = image_size, network_size
    if width < net_width or height < net_height:
        check.warnings.append(f"the {width}x{height} frames are smaller than the {net_width}x{net_height} network "
                              "input: they are upsampled, and fine detail is missing")
    reference_size = tuple(trained["image_size"]) if trained else network_size
    aspect, reference_aspect = width / height, reference_size[0] / reference_size[1]
    # Without K the aspect ratio is all there is to compare; with K (and a training camera) the
    # focal lengths below are: a crop to the training view (--match-training-camera) has another
    # aspect ratio than the training frames, and its resize gives exactly the training camera.
    if _relative_difference(aspect, reference_aspect) > CAMERA_TOLERANCE and K is None:
        what = f"the {reference_size[0]}x{reference_size[1]} training frames" if trained else "the network input"
        check.warnings.append(f"the frames' aspect ratio {aspect:.2f} differs from {reference_aspect:.2f} of {what}: "
                              f"resized to {net_width}x{net_height}, they are stretched differently")
    if network_K is not None and trained:
        trained_K = np.asarray(trained["K"], dtype=np.float64)
        off = [_relative_difference(network_K[i, i], trained_K[i, i]) for i in (0, 1)]
        if max(off) > CAMERA_TOLERANCE:
            check.warnings.append(
                f"the network was trained at {_describe(trained_K, network_size)}; these frames give "
                f"{_describe(network_K, network_size)}: depth and motion are learned for the training camera "
                "(crop the frames to its view with --match-training-camera, where they see wider)"
            )
    return check


def training_view_crop(
    K: np.ndarray, image_size: Sequence[int], network_size: Sequence[int], trained_K: np.ndarray
) -> tuple[int, int, int, int]:
    """The crop ``(x0, y0, w, h)`` of the frames that gives the training camera at the network input.

    Resizing a ``w x h`` crop to ``(W, H)`` gives ``fx' = fx W / w``; ``w = fx W / fx_trained``
    makes it the training focal length, and ``x0`` puts the principal point where the training
    camera has it (docs/conventions.md, intrinsics). Where the frames see less than the training
    camera (``w > W0``) the whole width is kept (and likewise for the height); the crop is
    clamped inside the frame.

    Args:
        K: ``(3, 3)`` intrinsics of the frames; image_size: their ``(W0, H0)``.
        network_size: ``(W, H)``; trained_K: ``(3, 3)`` training intrinsics at the network input.

    Returns:
        Integer pixels: left column, top row, width, height.
    """
    K, trained_K = np.asarray(K, np.float64), np.asarray(trained_K, np.float64)
    box = []
    for axis in (0, 1):
        frame, network = int(image_size[axis]), int(network_size[axis])
        extent = min(frame, max(1, int(round(K[axis, axis] * network / trained_K[axis, axis]))))
        scale = network / extent
        centre_in_crop = (trained_K[axis, 2] + 0.5) / scale - 0.5
        start = int(round(K[axis, 2] - centre_in_crop))
        box.append((min(max(start, 0), frame - extent), extent))
    (x0, width), (y0, height) = box
    return x0, y0, width, height


def crop_intrinsics(K: np.ndarray, x0: int, y0: int) -> np.ndarray:
    """The intrinsics of a crop whose top-left pixel is ``(x0, y0)`` of the frame."""
    cropped = np.array(K, dtype=np.float64, copy=True)
    cropped[0, 2] -= x0
    cropped[1, 2] -= y0
    return cropped


__all__ = ["CAMERA_TOLERANCE", "CameraCheck", "check_camera", "crop_intrinsics", "training_view_crop"]
