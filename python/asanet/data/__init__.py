"""Data: synthetic dynamic scenes, KITTI raw / odometry and video snippets (SPEC §6, §8).

Datasets return dicts of tensors described in :mod:`asanet.data.snippets`; augmentation is in
:mod:`asanet.data.transforms`; the generator is :mod:`asanet.data.synthetic`.
"""

from .calibration import read_calibration_file, read_intrinsics_file
from .ground_truth import export_ground_truth_depth, load_ground_truth_depth
from .images import FrameCache
from .kitti_odometry import KittiOdometryDataset
from .kitti_raw import KittiRawDataset, read_split
from .snippets import SnippetDataset
from .transforms import SnippetAugmentation, flip_intrinsics, scale_intrinsics
from .velodyne import project_velodyne, read_velodyne_points, velodyne_depth
from .video import VideoDataset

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
