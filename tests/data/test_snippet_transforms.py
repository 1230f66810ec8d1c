"""Intrinsics scaling / flipping and the snippet augmentation (docs/method.md, training)."""

import numpy as np
import pytest
import torch

import asanet.ops as ops
from asanet.data import KittiOdometryDataset, SnippetAugmentation, flip_intrinsics, scale_intrinsics
from asanet.data.transforms import adjust_brightness, adjust_hue, adjust_saturation, flip_pose


def test_scale_intrinsics_follows_the_pixel_centre_rule():
    K = np.array([[700.0, 0.0, 620.5], [0.0, 710.0, 187.0], [0.0, 0.0, 1.0]])
    scaled = scale_intrinsics(K, (1242, 375), (640, 192))
    assert scaled[0, 0] == pytest.approx(700.0 * 640 / 1242)
    assert scaled[0, 2] == pytest.approx((620.5 + 0.5) * 640 / 1242 - 0.5)
    assert scaled[1, 2] == pytest.approx((187.0 + 0.5) * 192 / 375 - 0.5)
    np.testing.assert_allclose(scale_intrinsics(scaled, (640, 192), (1242, 375)), K, atol=1e-9)
    flipped = flip_intrinsics(scaled, 640)
    assert flipped[0, 2] == pytest.approx(639 - scaled[0, 2])
    np.testing.assert_allclose(flip_intrinsics(flipped, 640), scaled)


def test_hue_rotation_of_primaries():
    red = torch.tensor([1.0, 0.0, 0.0]).reshape(3, 1, 1)
    np.testing.assert_allclose(adjust_hue(red, 1.0 / 3.0).flatten().numpy(), [0, 1, 0], atol=1e-6)
    grey = torch.full((3, 2, 2), 0.4)
    torch.testing.assert_close(adjust_hue(grey, 0.25), grey)


def test_colour_jitter_is_one_draw_per_snippet_and_leaves_loss_images_alone(synthetic_root):
    dataset = KittiOdometryDataset(synthetic_root, size=None)
    plain = dataset[1]
    augmentation = SnippetAugmentation(jitter_probability=1.0, flip_probability=0.0)
    sample = augmentation(dict(plain), generator=torch.Generator().manual_seed(5))
    replay = torch.Generator().manual_seed(5)
    torch.rand(2, generator=replay, dtype=torch.float64)
    jitter = augmentation.draw_jitter(replay)
    for key in ("image_prev", "image", "image_next"):
        torch.testing.assert_close(sample[key], plain[key])  # losses see the original frames
        torch.testing.assert_close(sample[f"{key}_aug"], jitter(plain[key]))
        assert not torch.equal(sample[f"{key}_aug"], plain[key])


def test_flip_keeps_the_geometry_consistent(synthetic_root):
    """Warping the flipped snippet with flipped K and mirrored pose gives the flipped warp."""
    dataset = KittiOdometryDataset(synthetic_root, size=None)
    plain = dataset[2]
    flipped = SnippetAugmentation(jitter_probability=0.0, flip_probability=1.0)(dict(plain))
    assert bool(flipped["flipped"])
    width = plain["image"].shape[-1]
    assert float(flipped["K"][0, 2]) == pytest.approx(width - 1 - float(plain["K"][0, 2]))

    def warp(sample):
        depth = sample["depth_gt"][None]
        depth = torch.where(depth > 0, depth, torch.full_like(depth, 1e4))
        return ops.inverse_warp(sample["image_next"][None], depth, sample["K"], sample["next_T_tgt"][None, :3])

    original, mirrored = warp(plain), warp(flipped)
    inside = (original.valid * mirrored.valid.flip(-1)) > 0
    difference = (original.warped - mirrored.warped.flip(-1)).abs().amax(1, keepdim=True)
    assert inside.float().mean() > 0.5
    assert float(difference[inside].max()) < 1e-3
    flow_x = original.coords[:, :1] - torch.arange(width, dtype=torch.float32)
    mirrored_flow_x = mirrored.coords[:, :1] - torch.arange(width, dtype=torch.float32)
    torch.testing.assert_close(flow_x[inside], -mirrored_flow_x.flip(-1)[inside], atol=1e-3, rtol=0)


def test_augmentation_rejects_bad_parameters():
    with pytest.raises(ValueError, match="flip_probability"):
        SnippetAugmentation(flip_probability=1.5)
    with pytest.raises(ValueError, match="hue"):
        SnippetAugmentation(hue=0.7)
    with pytest.raises(TypeError, match="augmentation"):
        KittiOdometryDataset("unused", augmentation="flip")


def test_flip_pose_mirrors_x_and_keeps_a_rotation():
    from asanet.geometry import pose_vector_to_matrix

    a_T_b = pose_vector_to_matrix(torch.tensor([[0.1, -0.2, 0.3, 1.0, 2.0, 3.0]], dtype=torch.float64))
    mirror = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=torch.float64))
    flipped = flip_pose(a_T_b)
    torch.testing.assert_close(flipped, mirror @ a_T_b @ mirror)
    assert torch.linalg.det(flipped[0, :3, :3]).item() == pytest.approx(1.0)
    torch.testing.assert_close(flip_pose(flipped), a_T_b)


def test_brightness_and_saturation_follow_their_formulas():
    image = torch.tensor([0.2, 0.5, 0.9]).reshape(3, 1, 1)
    torch.testing.assert_close(adjust_brightness(image, 1.5).flatten(), torch.tensor([0.3, 0.75, 1.0]))
    luma = 0.299 * 0.2 + 0.587 * 0.5 + 0.114 * 0.9
    torch.testing.assert_close(adjust_saturation(image, 0.0).flatten(), torch.full((3,), luma))
    torch.testing.assert_close(adjust_saturation(image, 1.0), image)


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda: scale_intrinsics(np.eye(4), (10, 10), (5, 5)), ValueError,
         r"K must have shape \(3, 3\), got shape \(4, 4\)"),
        (lambda: scale_intrinsics(np.eye(3), (10, 0), (5, 5)), ValueError,
         r"from_size must be a \(width, height\) with both at least 1"),
        (lambda: scale_intrinsics(np.eye(3), (10, 10), 5), TypeError, r"to_size must be a \(width, height\) pair"),
        (lambda: flip_intrinsics(np.eye(3)[:2], 640), ValueError, r"K must have shape \(\.\.\., 3, 3\)"),
        (lambda: flip_intrinsics(np.eye(3), 0), ValueError, "width must be a positive whole number"),
        (lambda: flip_pose(torch.eye(4)[:3]), ValueError,
         r"a_T_b must have shape \(\.\.\., 4, 4\), got shape \(3, 4\)"),
        (lambda: flip_pose(np.eye(4)), TypeError, "a_T_b must be a torch.Tensor"),
        (lambda: adjust_brightness(torch.rand(1, 4, 4), 1.1), ValueError, r"image must have shape \(\.\.\., 3, H, W\)"),
        (lambda: adjust_saturation(torch.zeros(3, 2, 2, dtype=torch.uint8), 1.1), TypeError,
         "image must be a floating-point torch.Tensor, got dtype torch.uint8"),
        (lambda: adjust_saturation(torch.rand(3, 2, 2), -0.5), ValueError, "factor must be a finite number >= 0"),
    ],
)
def test_bad_transform_inputs_raise(call, error, message):
    with pytest.raises(error, match=message):
        call()
