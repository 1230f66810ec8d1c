"""Synthetic dynamic driving scenes with exact ground truth (depth, camera poses, moving-object masks).

A vectorised numpy ray caster (no GL): a camera 1.65 m above a textured road drives about
1 m/frame along a gently curving street (constant curvature per sequence, a slow weave inside
its lane, small pitch/roll jitter) between brick facades with windows and side streets, past
poles and parked cars, while other cars move on their own (same direction at another speed,
oncoming, crossing). The sky is at infinity. Textures are procedural multi-octave value noise,
deterministic by seed and filtered to the pixel footprint (see :mod:`.noise`); exposure varies
by about 2 % between frames.

Output is the KITTI odometry layout plus ``depth/`` and ``dynamic_mask/`` (see :mod:`.writer`),
so :class:`asanet.data.KittiOdometryDataset` reads it.

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset
    >>> out = Path(tempfile.mkdtemp()) / "synthetic"
    >>> write_synthetic_dataset(out, SyntheticConfig(sequences=1, frames=10, width=128, height=48)) == out
    True
    >>> sorted(path.name for path in out.iterdir())
    ['poses', 'sequences']
    >>> import shutil; shutil.rmtree(out.parent)
"""

from .renderer import RenderedFrame
from .sequence import SyntheticConfig, SyntheticSequence, synthetic_intrinsics
from .writer import MAX_STORED_DEPTH, depth_to_png, write_synthetic_dataset

__all__ = [
    "MAX_STORED_DEPTH",
    "RenderedFrame",
    "SyntheticConfig",
    "SyntheticSequence",
    "depth_to_png",
    "synthetic_intrinsics",
    "write_synthetic_dataset",
]
