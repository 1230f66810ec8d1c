"""Ego-motion direction and rotation errors on constructed poses."""

import math

import numpy as np
import pytest
import torch

from asanet.metrics import rotation_angle_error, translation_direction_cosine


def rotation_about(axis, angle):
    """Rodrigues' formula, float64 ``(3, 3)``."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * skew + (1 - math.cos(angle)) * skew @ skew


def transforms(rotations, translations, rows=4):
    out = np.zeros((len(rotations), rows, 4))
    for index, (rotation, translation) in enumerate(zip(rotations, translations)):
        out[index, :3, :3] = rotation
        out[index, :3, 3] = translation
        if rows == 4:
            out[index, 3, 3] = 1.0
    return torch.from_numpy(out)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_translation_cosine_constructed(dtype):
    rng = np.random.default_rng(0)
    rotations_pred = [rotation_about(rng.normal(size=3), rng.uniform(0, 1)) for _ in range(5)]
    rotations_true = [rotation_about(rng.normal(size=3), rng.uniform(0, 1)) for _ in range(5)]
    true_t = [[0.0, 0.0, 1.0], [1.0, 2.0, 3.0], [1.0, 0.0, 0.0], [0.3, -0.2, 0.9], [0.0, 1.0, 1.0]]
    pred_t = [
        [0.0, 0.0, 0.2],  # same direction, other scale: 1
        [-2.0, -4.0, -6.0],  # opposite: -1
        [0.0, 5.0, 0.0],  # orthogonal: 0
        [0.3, -0.2, 0.9],  # identical: 1
        [0.0, 1.0, 0.0],  # 45 degrees
    ]
    cosine = translation_direction_cosine(
        transforms(rotations_pred, pred_t).to(dtype),
        transforms(rotations_true, true_t, rows=3).to(dtype),
    )
    assert cosine.shape == (5,) and cosine.dtype == dtype
    expected = torch.tensor([1.0, -1.0, 0.0, 1.0, math.sqrt(0.5)], dtype=dtype)
    torch.testing.assert_close(cosine, expected, atol=1e-6, rtol=0)


def test_translation_cosine_nan_for_zero_translation():
    pred = transforms([np.eye(3)] * 3, [[0, 0, 0], [0, 0, 1], [0, 0, 1e-20]])
    true = transforms([np.eye(3)] * 3, [[0, 0, 1], [0, 0, 0], [0, 0, 1]])
    cosine = translation_direction_cosine(pred, true)
    assert torch.isnan(cosine).all()
    cosine = translation_direction_cosine(pred, true, eps=0.0)  # tiny but nonzero is fine
    assert torch.isnan(cosine[:2]).all() and cosine[2] == 1.0


def test_translation_cosine_rejects_bad_input():
    pose = torch.eye(4).expand(2, 4, 4)
    message = r"pred_src_T_tgt: expected shape \(B, 3, 4\) or \(B, 4, 4\), got \(4, 4\)"
    with pytest.raises(ValueError, match=message):
        translation_direction_cosine(torch.eye(4), pose)
    with pytest.raises(ValueError, match=r"true_src_T_tgt: expected shape .*got \(2, 3, 3\)"):
        translation_direction_cosine(pose, torch.eye(3).expand(2, 3, 3))
    with pytest.raises(ValueError, match=r"pred_src_T_tgt: expected batch size 2 .*\(3, 4, 4\)"):
        translation_direction_cosine(torch.eye(4).expand(3, 4, 4), pose)
    with pytest.raises(TypeError, match="pred_src_T_tgt: expected a floating dtype"):
        translation_direction_cosine(torch.eye(4, dtype=torch.int64).expand(2, 4, 4), pose)


def test_rotation_angle_error_constructed():
    rng = np.random.default_rng(1)
    angles = [0.0, 0.1, 1.0, 2.5, math.pi]
    base = [rotation_about(rng.normal(size=3), rng.uniform(0, 3)) for _ in angles]
    # pred^-1 true = delta  <=>  true = pred @ delta.
    true = [rotation @ rotation_about(rng.normal(size=3), angle) for rotation, angle in zip(base, angles)]
    error = rotation_angle_error(transforms(base, [[1, 2, 3]] * 5), transforms(true, [[0, 0, 0]] * 5, rows=3))
    assert error.shape == (5,) and error.dtype == torch.float64
    torch.testing.assert_close(error, torch.tensor(angles, dtype=torch.float64), atol=1e-6, rtol=0)
    # (B, 3, 3) rotations are accepted, and the error is symmetric.
    rotations_base = torch.from_numpy(np.stack(base))
    rotations_true = torch.from_numpy(np.stack(true))
    torch.testing.assert_close(rotation_angle_error(rotations_true, rotations_base), error)
    with pytest.raises(ValueError, match=r"true: expected shape .*got \(5, 2, 3\)"):
        rotation_angle_error(rotations_base, rotations_base[:, :2])
