"""The per-pixel motion-field composition ``T^F(p) = exp(ΔT(p)) · T``."""

import pytest
import torch

from asanet.geometry import pose_vector_to_matrix
from asanet.networks import motion_field_src_T_tgt


def test_zero_residual_gives_ego_motion_at_every_pixel():
    ego = pose_vector_to_matrix(torch.tensor([[0.02, -0.01, 0.03, 0.5, 0.1, 1.2], [0.0, 0.1, 0.0, -0.3, 0.0, 0.4]]))
    per_pixel = motion_field_src_T_tgt(torch.zeros(2, 6, 4, 5), ego, image_size=(8, 10))
    assert per_pixel.shape == (2, 8, 10, 3, 4)
    assert torch.equal(per_pixel, ego[:, None, None, :3, :].expand(2, 8, 10, 3, 4))


def test_residual_composes_on_the_left_of_the_ego_motion():
    generator = torch.Generator().manual_seed(5)
    ego = pose_vector_to_matrix(0.1 * torch.randn(1, 6, generator=generator, dtype=torch.float64))
    residual = 0.1 * torch.randn(1, 6, 2, 3, generator=generator, dtype=torch.float64)
    per_pixel = motion_field_src_T_tgt(residual, ego)
    for v in range(2):
        for u in range(3):
            expected = pose_vector_to_matrix(residual[0, :, v, u]) @ ego[0]
            torch.testing.assert_close(per_pixel[0, v, u], expected[:3])


def test_residual_is_upsampled_bilinearly_to_the_image_size():
    constant = torch.tensor([0.01, 0.02, -0.03, 0.4, 0.5, 0.6]).reshape(1, 6, 1, 1).expand(1, 6, 2, 3)
    ego = torch.eye(4).unsqueeze(0)
    per_pixel = motion_field_src_T_tgt(constant.contiguous(), ego, image_size=(4, 6))
    expected = pose_vector_to_matrix(constant[0, :, 0, 0])[:3]
    torch.testing.assert_close(per_pixel, expected.expand(1, 4, 6, 3, 4))


def test_bad_inputs_raise():
    with pytest.raises(TypeError, match="residual must be a torch.Tensor, got ndarray"):
        motion_field_src_T_tgt(torch.zeros(1, 6, 2, 2).numpy(), torch.eye(4)[None])
    with pytest.raises(TypeError, match="src_T_tgt has dtype torch.float64 but residual has torch.float32"):
        motion_field_src_T_tgt(torch.zeros(1, 6, 2, 2), torch.eye(4, dtype=torch.float64)[None])
    with pytest.raises(ValueError, match="src_T_tgt is on meta but residual is on cpu"):
        motion_field_src_T_tgt(torch.zeros(1, 6, 2, 2), torch.eye(4, device="meta")[None])
    with pytest.raises(ValueError, match=r"residual must be a \(B, 6, h, w\)"):
        motion_field_src_T_tgt(torch.zeros(1, 3, 2, 2), torch.eye(4)[None])
    with pytest.raises(ValueError, match="src_T_tgt must be a"):
        motion_field_src_T_tgt(torch.zeros(2, 6, 2, 2), torch.eye(4)[None])
    with pytest.raises(ValueError, match="image_size must be a positive"):
        motion_field_src_T_tgt(torch.zeros(1, 6, 2, 2), torch.eye(4)[None], image_size=(0, 4))
