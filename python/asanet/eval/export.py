"""``torch.export`` of a trained model: DepthNet to metric-less depth, and the VO path.

Two programs, each with a dynamic batch dimension, saved with ``torch.export.save``:

- ``depth.pt2``: ``images (B, 3, H, W)`` RGB in ``[0, 1]`` -> ``depth (B, 1, H, W)`` (metres up to
  the monocular scale, DepthNet's finest scale through ``disp_to_depth``);
- ``vo.pt2``: ``earlier, later (B, 3, H, W)`` -> ``(later_T_earlier (B, 4, 4), pose_vector (B, 6))``:
  :class:`~asanet.networks.EgoMotionPath`, the path :meth:`TrainedModel.relative_motion` runs, whose
  ``(target, source)`` are the pair stacked ``(earlier, later)`` as the trainer stacks it.

Each is run against the eager networks on random inputs before it is written; a disagreement
beyond :data:`EXPORT_TOLERANCE` is an error. Load with ``torch.export.load(path).module()``.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Optional, Sequence

import torch
from torch import nn

from .._atomic import write_bytes_atomic, write_json_atomic
from ..networks.depth import disp_to_depth
from ..networks.motion import EgoMotionPath
from .model import TrainedModel

#: Largest absolute difference allowed between exported and eager outputs.
EXPORT_TOLERANCE = 1e-4


class DepthProgram(nn.Module):
    """DepthNet's finest-scale depth: ``images (B, 3, H, W)`` -> ``depth (B, 1, H, W)``."""

    def __init__(self, depth_net: nn.Module, min_depth: float, max_depth: float) -> None:
        super().__init__()
        self.depth_net, self.min_depth, self.max_depth = depth_net, min_depth, max_depth

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return disp_to_depth(self.depth_net(images)[0], self.min_depth, self.max_depth)


def _export_checked(program: nn.Module, inputs: tuple, check_inputs: tuple, path: Path) -> dict:
    """Exports ``program`` with a dynamic batch, compares it with eager on ``check_inputs``, saves it."""
    import io

    batch = torch.export.Dim("batch", min=1, max=1024)
    shapes = tuple({0: batch} for _ in inputs)
    exported = torch.export.export(program, inputs, dynamic_shapes=shapes)
    with torch.no_grad():
        eager = program(*check_inputs)
        traced = exported.module()(*check_inputs)
    eager = eager if isinstance(eager, tuple) else (eager,)
    traced = traced if isinstance(traced, tuple) else (traced,)
    difference = max(float((got - want).abs().max()) for got, want in zip(traced, eager))
    if not difference <= EXPORT_TOLERANCE:
        raise ValueError(f"{path.name}: the exported program differs from the eager networks by {difference:.3g} "
                         f"(more than {EXPORT_TOLERANCE:g}); nothing was written")
    buffer = io.BytesIO()
    torch.export.save(exported, buffer)
    write_bytes_atomic(path, buffer.getvalue())
    return {"file": path.name, "inputs": [list(x.shape) for x in inputs], "batch": "dynamic",
            "max_difference": difference}


def export_model(model: TrainedModel, out: Path, size: Optional[Sequence[int]] = None) -> dict:
    """Writes ``depth.pt2``, ``vo.pt2`` and ``export.json`` (what was exported, checked how) into ``out``.

    Args:
        model: the trained networks (on the CPU).
        out: the output folder (created).
        size: input ``(width, height)``, multiples of 32; default the training size.

    Returns:
        What ``export.json`` holds.
    """
    out = Path(out)
    width, height = tuple(size) if size is not None else model.size
    # A contiguous copy: channels-last weights are views that torch.export.save stores less cleanly.
    system = copy.deepcopy(model.system).cpu().eval().to(memory_format=torch.contiguous_format)
    generator = torch.Generator().manual_seed(0)
    example = torch.rand(2, 3, height, width, generator=generator)
    check = torch.rand(3, 3, height, width, generator=generator)  # another batch size than the example's
    out.mkdir(parents=True, exist_ok=True)
    programs = {
        "depth": _export_checked(DepthProgram(system.depth_net, model.min_depth, model.max_depth), (example,),
                                 (check,), out / "depth.pt2"),
        "vo": _export_checked(EgoMotionPath(system.motion_net), (example, example.flip(0)),
                              (check, check.flip(0)), out / "vo.pt2"),
    }
    report = {
        "checkpoint": model.source,
        "size": [width, height],
        "pose_network": system.pose_network,
        "programs": programs,
        "tolerance": EXPORT_TOLERANCE,
        "outputs": {
            "depth": "depth (B, 1, H, W), metres up to the monocular scale",
            "vo": "later_T_earlier (B, 4, 4) and pose vector (B, 6) (rx, ry, rz, tx, ty, tz)",
        },
        "torch": torch.__version__,
    }
    write_json_atomic(out / "export.json", report)
    return report


__all__ = ["DepthProgram", "EXPORT_TOLERANCE", "export_model"]
