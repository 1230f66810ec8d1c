"""The motion-field regularisers and the as-trained M_dynamic: each against a direct evaluation of
its formula (docs/method.md, losses)."""

import math

import pytest
import torch

from asanet.losses import (
    Objective,
    ObjectiveConfig,
    motion_field_group_smoothness,
    motion_field_sparsity,
    selected_dynamic_mask,
)


def direct_sparsity(residual: torch.Tensor) -> float:
    """``mean 2 m sqrt(|r| / m + 1)`` with ``m`` the mean |r| of each image and channel, in loops."""
    batch, channels, height, width = residual.shape
    total = 0.0
    for b in range(batch):
        for c in range(channels):
            values = [abs(float(v)) for v in residual[b, c].flatten()]
            mean = sum(values) / len(values)
            total += sum(2 * mean * math.sqrt(v / (mean + 1e-12) + 1) for v in values)
    return total / residual.numel()


def direct_group_smoothness(residual: torch.Tensor) -> float:
    """``mean sqrt(dx^2 + dy^2 + 1e-12)`` of the field divided by its mean |r|, in loops."""
    batch, channels, height, width = residual.shape
    total, count = 0.0, 0
    for b in range(batch):
        for c in range(channels):
            plane = residual[b, c].tolist()
            mean = sum(abs(v) for row in plane for v in row) / (height * width)
            for y in range(height - 1):
                for x in range(width - 1):
                    dx = (plane[y][x + 1] - plane[y][x]) / (mean + 1e-12)
                    dy = (plane[y + 1][x] - plane[y][x]) / (mean + 1e-12)
                    total += math.sqrt(dx * dx + dy * dy + 1e-12)
                    count += 1
    return total / count


def test_sparsity_matches_its_formula_and_is_scale_free():
    residual = torch.randn(2, 3, 5, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    assert float(motion_field_sparsity(residual)) == pytest.approx(direct_sparsity(residual), rel=1e-12)
    assert float(motion_field_sparsity(torch.zeros(1, 6, 4, 4))) == 0.0
    # The gradient with respect to |r| is 1 / sqrt(|r| / m + 1): the same for a field and its multiple.
    scaled = [(residual * factor).requires_grad_() for factor in (1.0, 7.0)]
    grads = [torch.autograd.grad(motion_field_sparsity(field), field)[0] for field in scaled]
    torch.testing.assert_close(grads[0], grads[1])
    magnitude = residual.abs()
    expected = torch.sign(residual) / torch.sqrt(magnitude / magnitude.mean(dim=(2, 3), keepdim=True) + 1)
    torch.testing.assert_close(grads[0] * residual.numel(), expected, rtol=1e-10, atol=1e-12)


def test_group_smoothness_matches_its_formula_and_vanishes_on_constant_fields():
    residual = torch.randn(2, 2, 4, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    assert float(motion_field_group_smoothness(residual)) == pytest.approx(direct_group_smoothness(residual), rel=1e-12)
    constant = torch.full((1, 3, 5, 5), 0.3, dtype=torch.float64)
    assert float(motion_field_group_smoothness(constant)) == pytest.approx(1e-6, rel=1e-6)
    piecewise = constant.clone()
    piecewise[..., :, 3:] = -0.2  # one vertical edge costs more than none
    assert float(motion_field_group_smoothness(piecewise)) > 0.1
    with pytest.raises(ValueError, match="at least 2x2"):
        motion_field_group_smoothness(torch.zeros(1, 3, 1, 5))


def test_selected_dynamic_mask_takes_the_chosen_source():
    generator = torch.Generator().manual_seed(2)
    dynamic = (torch.rand(2, 2, 3, 4, generator=generator) > 0.5).float()
    index = torch.randint(0, 2, (2, 1, 3, 4), generator=generator)
    selected = selected_dynamic_mask(dynamic, index)
    for b, y, x in ((b, y, x) for b in range(2) for y in range(3) for x in range(4)):
        assert selected[b, 0, y, x] == dynamic[b, int(index[b, 0, y, x]), y, x]


def objective_inputs(generator, scales=2, batch=1, height=16, width=24):
    image = lambda: torch.rand(batch, 3, height, width, generator=generator, dtype=torch.float64)  # noqa: E731
    disparities = lambda: [torch.rand(batch, 1, height >> s, width >> s, generator=generator,  # noqa: E731
                                      dtype=torch.float64) for s in range(scales)]
    residuals = lambda: [0.01 * torch.randn(batch, 6, height >> s, width >> s, generator=generator,  # noqa: E731
                                            dtype=torch.float64) for s in range(scales)]
    pose = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    pose[:, 2, 3] = 0.1
    K = torch.tensor([[20.0, 0, 11.5], [0, 20.0, 7.5], [0, 0, 1]], dtype=torch.float64)
    return (image(), [image(), image()], K, disparities(), [disparities(), disparities()], [pose, pose.clone()],
            [residuals(), residuals()])


@pytest.mark.parametrize("phase", [2, 3])
def test_objective_adds_each_regulariser_with_its_weight(phase):
    inputs = objective_inputs(torch.Generator().manual_seed(3))
    base = ObjectiveConfig(num_scales=2)
    weighted = ObjectiveConfig(num_scales=2, motion_sparsity_weight=0.5, motion_group_smoothness_weight=0.25)
    plain, regularised = Objective(base)(phase, *inputs), Objective(weighted)(phase, *inputs)
    residuals = inputs[-1]
    sparsity = sum(motion_field_sparsity(per[s]) for s in range(2) for per in residuals) / 4
    group = sum(motion_field_group_smoothness(per[s]) for s in range(2) for per in residuals) / 4
    torch.testing.assert_close(regularised.terms["motion_sparsity"], sparsity)
    torch.testing.assert_close(regularised.terms["motion_group_smoothness"], group)
    torch.testing.assert_close(regularised.loss, plain.loss + 0.5 * sparsity + 0.25 * group)
    assert "motion_sparsity" not in plain.terms and "motion_group_smoothness" not in plain.terms
    assert "motion_sparsity" not in Objective(weighted)(1, *inputs[:-1]).terms  # phase 1 has no field


def test_regulariser_weights_are_checked():
    with pytest.raises(ValueError, match="motion_sparsity_weight"):
        ObjectiveConfig(motion_sparsity_weight=-1.0)
    with pytest.raises(ValueError, match="motion_group_smoothness_weight"):
        ObjectiveConfig(motion_group_smoothness_weight=float("nan"))


def test_auto_select_floor_is_eq_10_with_the_floor_added():
    """``M_dyn = [pe_r + ε_p > η (pe_d + ε_p)] [ge_r + ε_g > η (ge_d + ε_g)]``; the minima, the auto-mask
    and the selected errors are those of the paper's rule applied to that mask."""
    from asanet.losses import PHASE_TERMS, ObjectiveInputs

    inputs = ObjectiveInputs(*objective_inputs(torch.Generator().manual_seed(5), scales=1))
    config = ObjectiveConfig(num_scales=1, eta=1.2, auto_select_pe_floor=0.05, auto_select_ge_floor=0.02)
    objective = Objective(config)
    result = objective.compute(3, inputs)
    errors = objective._scale_errors(inputs, PHASE_TERMS[3], 0, objective._scale_depths(inputs, 0)).errors
    pe_r, pe_d, ge_r, ge_d = (torch.cat(errors[key], 1) for key in ("pe_rigid", "pe_dynamic", "ge_rigid", "ge_dynamic"))
    dynamic = (pe_r + 0.05 > 1.2 * (pe_d + 0.05)) & (ge_r + 0.02 > 1.2 * (ge_d + 0.02))
    assert torch.equal(result.dynamic_mask > 0, dynamic)
    plain = (pe_r > 1.2 * pe_d) & (ge_r > 1.2 * ge_d)
    assert bool((plain & ~dynamic).any()) and not bool((dynamic & ~plain).any())  # the floor only removes
    pe_selected = torch.where(dynamic, pe_d, pe_r).amin(1, keepdim=True)
    identity = objective._identity_errors(inputs).amin(1, keepdim=True)
    auto_mask = pe_selected < identity
    torch.testing.assert_close(result.auto_mask > 0, auto_mask)
    ge_selected = torch.where(dynamic, ge_d, ge_r).amin(1, keepdim=True)
    expected_photometric = (auto_mask * pe_selected).mean()
    expected_geometric = (auto_mask * ge_selected).mean()
    torch.testing.assert_close(result.terms["photometric"], expected_photometric, rtol=1e-12, atol=1e-15)
    torch.testing.assert_close(result.terms["geometric"], expected_geometric, rtol=1e-12, atol=1e-15)
