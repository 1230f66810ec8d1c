"""Data: synthetic dynamic scenes, KITTI raw / odometry and video snippets (docs/evaluation.md, data;
augmentation: docs/method.md, training).

Datasets return dicts of tensors described in :mod:`asanet.data.snippets`; augmentation is in
:mod:`asanet.data.transforms`; the generator is :mod:`asanet.data.synthetic`.
"""

from importlib import import_module
from typing import Any

#: Public name -> defining submodule. Imported on first use, so that the synthetic generator's
#: worker processes (which import only :mod:`asanet.data.synthetic`) do not load torch.
_EXPORTS = {
    "read_calibration_file": "calibration",
    "read_intrinsics_file": "calibration",
    "export_ground_truth_depth": "ground_truth",
    "load_ground_truth_depth": "ground_truth",
    "FrameCache": "images",
    "KittiOdometryDataset": "kitti_odometry",
    "KittiRawDataset": "kitti_raw",
    "read_split": "kitti_raw",
    "SnippetDataset": "snippets",
    "SnippetAugmentation": "transforms",
    "flip_intrinsics": "transforms",
    "scale_intrinsics": "transforms",
    "project_velodyne": "velodyne",
    "read_velodyne_points": "velodyne",
    "velodyne_depth": "velodyne",
    "VideoDataset": "video",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = [
    "FrameCache",
    "KittiOdometryDataset",
    "KittiRawDataset",
    "SnippetAugmentation",
    "SnippetDataset",
    "VideoDataset",
    "export_ground_truth_depth",
    "flip_intrinsics",
    "load_ground_truth_depth",
    "project_velodyne",
    "read_calibration_file",
    "read_intrinsics_file",
    "read_split",
    "scale_intrinsics",
    "velodyne_depth",
]
