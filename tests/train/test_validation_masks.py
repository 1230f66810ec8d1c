"""Validation measures M_dynamic exactly as the objective trains it, and the ASA attention."""

import math

import torch

from asanet.losses import Objective, ObjectiveConfig, selected_dynamic_mask
from asanet.metrics import mask_metrics
from asanet.networks.system import DepthMotionSystem, run_networks
from asanet.train.validation import moving_object_masks, validate

HEIGHT, WIDTH = 64, 96


def system_with_a_moving_field() -> DepthMotionSystem:
    """Untrained networks whose motion field differs from the ego-motion (random output layers)."""
    torch.manual_seed(3)
    system = DepthMotionSystem(18, "asanet", "temporal", channels_last=False).eval()
    with torch.no_grad():
        for output_conv in system.motion_net.motion_field_decoder.decoder.output_convs:
            output_conv[1].weight.normal_(std=0.5)
    return system


def snippets(count: int = 3) -> list[dict]:
    generator = torch.Generator().manual_seed(4)
    K = torch.tensor([[0.58 * WIDTH, 0, (WIDTH - 1) / 2], [0, 1.92 * HEIGHT, (HEIGHT - 1) / 2], [0, 0, 1.0]])
    samples = []
    for _ in range(count):
        moving = torch.zeros(1, HEIGHT, WIDTH)
        moving[:, 20:40, 30:60] = 1.0
        samples.append({"image": torch.rand(3, HEIGHT, WIDTH, generator=generator),
                        "image_prev": torch.rand(3, HEIGHT, WIDTH, generator=generator),
                        "image_next": torch.rand(3, HEIGHT, WIDTH, generator=generator),
                        "K": K, "dynamic_mask_gt": moving})
    return samples


def batch_of(samples: list[dict]) -> dict:
    return {key: torch.stack([sample[key] for sample in samples]) for key in samples[0]}


def test_masks_are_those_of_the_training_objective():
    system, config = system_with_a_moving_field(), ObjectiveConfig(eta=1.05)
    batch = batch_of(snippets())
    found = moving_object_masks(system, config, batch)
    with torch.no_grad():  # the training call: all four scales, the source depths, phase 3
        outputs = run_networks(system, batch, 3, with_source_depth=True, augmented=False)
        trained = Objective(config).of_batch(3, batch, outputs)
    expected = selected_dynamic_mask(trained.dynamic_mask, trained.source_index) > 0
    assert torch.equal(found.dynamic, expected)
    assert 0 < float(expected.float().mean()) < 1  # a mask that says something
    # Both tests of eq. 10: the photometric test alone selects other pixels.
    photometric_only = moving_object_masks(system, ObjectiveConfig(eta=1.05, geometric_weight=0.0), batch)
    assert not torch.equal(photometric_only.dynamic, found.dynamic)
    assert found.attention_dynamic.shape == (3, 1, HEIGHT, WIDTH)
    assert bool(((found.attention_dynamic > 0) & (found.attention_dynamic < 1)).all())


def test_validate_reports_the_masks_and_their_shares():
    system, config, samples = system_with_a_moving_field(), ObjectiveConfig(eta=1.05), snippets()
    summary = validate(system, config, samples, range(len(samples)), torch.device("cpu"), batch_size=2)
    found = moving_object_masks(system, config, batch_of(samples))
    truth = batch_of(samples)["dynamic_mask_gt"] > 0
    for name, predicted in (("dynamic", found.dynamic), ("attention", found.attention_dynamic > 0.5)):
        expected = mask_metrics(predicted, truth)
        for key in ("precision", "recall", "iou"):
            assert summary[f"{name}_{key}"] == expected[key] or (
                math.isnan(summary[f"{name}_{key}"]) and math.isnan(expected[key]))
        assert summary[f"{name}_share"] == int(predicted.sum()) / predicted.numel()
    assert summary["movers_share"] == int(truth.sum()) / truth.numel()
