"""Shared inputs of the operator tests: intrinsics and random rigid poses."""

import pytest
import torch


def rotation_from_axis_angle(axis_angle: torch.Tensor) -> torch.Tensor:
    """``(..., 3)`` axis-angle -> ``(..., 3, 3)`` rotation via the matrix exponential."""
    zero = torch.zeros_like(axis_angle[..., 0])
    rx, ry, rz = axis_angle.unbind(-1)
    skew = torch.stack([zero, -rz, ry, rz, zero, -rx, -ry, rx, zero], dim=-1)
    return torch.linalg.matrix_exp(skew.reshape(*axis_angle.shape[:-1], 3, 3))


@pytest.fixture
def make_pose():
    """Factory of random ``(*batch_shape, 3, 4)`` rigid transforms."""

    def make(batch_shape, dtype, rotation_scale=0.05, translation_scale=0.2, generator=None):
        axis_angle = torch.randn(*batch_shape, 3, dtype=dtype, generator=generator) * rotation_scale
        translation = torch.randn(*batch_shape, 3, 1, dtype=dtype, generator=generator) * translation_scale
        return torch.cat([rotation_from_axis_angle(axis_angle), translation], dim=-1)

    return make


@pytest.fixture
def make_intrinsics():
    """Factory of a plausible ``(3, 3)`` pinhole K for an ``H x W`` image (non-integer centre)."""

    def make(height, width, dtype):
        return torch.tensor(
            [[0.58 * width, 0.0, 0.5 * width - 0.37], [0.0, 1.92 * height, 0.5 * height - 0.21], [0.0, 0.0, 1.0]],
            dtype=dtype,
        )

    return make
