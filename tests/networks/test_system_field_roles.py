"""The motion field's role under both pair orders: each pair's field lives on its target's pixels.

The decoder's output layers are set to give a known constant residual per role (``a`` with the
first frame as the target, ``b`` with the second), so the field the system hands the objective
for the previous and the next pair is known exactly, and so is the pose it must compose with.
"""

import pytest
import torch

from asanet import ops
from asanet.geometry import invert_pose, pose_vector_to_matrix
from asanet.networks import FIELD_ROLES
from asanet.networks.motion import POSE_OUTPUT_SCALE
from asanet.networks.system import DepthMotionSystem

ROLE_RESIDUALS = {"first_is_target": (0.01, -0.02, 0.03, 0.4, -0.1, 0.2),
                  "second_is_target": (-0.03, 0.01, 0.02, -0.3, 0.25, -0.15)}


def system_with_known_field(pair_order: str, kind: str = "se3") -> DepthMotionSystem:
    torch.manual_seed(0)
    system = DepthMotionSystem(18, "asanet", pair_order, channels_last=False, field_kind=kind).eval()
    decoder = system.motion_net.motion_field_decoder
    per_role = decoder.channels_per_role
    bias = torch.cat([torch.tensor(ROLE_RESIDUALS[role][6 - per_role:]) for role in FIELD_ROLES]) / POSE_OUTPUT_SCALE
    with torch.no_grad():
        for output_conv in decoder.decoder.output_convs:
            output_conv[1].weight.zero_()
            output_conv[1].bias.copy_(bias)
    return system


def frames(seed: int = 1):
    generator = torch.Generator().manual_seed(seed)
    return [torch.rand(2, 3, 64, 64, generator=generator) for _ in range(3)]  # target, previous, next


def expected_residual(role: str, kind: str) -> torch.Tensor:
    values = torch.tensor(ROLE_RESIDUALS[role])
    if kind == "translation":
        values[:3] = 0.0
    return values


@pytest.mark.parametrize("kind", ["se3", "translation"])
@pytest.mark.parametrize("pair_order", ["temporal", "target_first"])
def test_each_pair_gets_the_field_of_its_role(pair_order, kind):
    system = system_with_known_field(pair_order, kind)
    target, previous, following = frames()
    with torch.no_grad():
        outputs = system(target, previous, following, phase=2, with_source_depth=False)
    # Temporal order stacks (I_{t-1}, I_t): the target is the pair's second frame.
    roles = ("second_is_target", "first_is_target") if pair_order == "temporal" else ("first_is_target",) * 2
    for source, role in enumerate(roles):
        for residual in outputs.motion_residuals[source]:
            want = expected_residual(role, kind).view(1, 6, 1, 1).expand_as(residual)
            torch.testing.assert_close(residual, want, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("pair_order", ["temporal", "target_first"])
def test_field_poses_map_target_pixels_into_each_source(pair_order):
    """``T^F = exp(ΔT) · src_T_tgt`` per pair, with ``src_T_tgt`` predicted independently from
    the pair as the network sees it (and inverted where the target is the second frame)."""
    # In float64: the system runs both pairs through the encoder in one batch, the prediction
    # below one pair at a time, and float32 convolutions of other batch sizes sum in other orders
    # (the algorithm oneDNN picks depends on the batch and the CPU's ISA).
    system = system_with_known_field(pair_order).double()
    target, previous, following = (frame.double() for frame in frames(2))
    motion_net = system.motion_net
    with torch.no_grad():
        outputs = system(target, previous, following, phase=3, with_source_depth=False)
        stacks = ([previous, target], [target, following]) if pair_order == "temporal" else (
            [target, previous], [target, following])
        predicted = [pose_vector_to_matrix(motion_net.ego_motion_decoder(motion_net.encoder(torch.cat(pair, 1))[0][-1]))
                     for pair in stacks]
    if pair_order == "temporal":
        predicted[0] = invert_pose(predicted[0])  # t_T_{t-1} predicted; the warp takes {t-1}_T_t
    roles = ("second_is_target", "first_is_target") if pair_order == "temporal" else ("first_is_target",) * 2
    for source, role in enumerate(roles):
        torch.testing.assert_close(outputs.src_T_tgt[source], predicted[source], rtol=1e-10, atol=1e-12)
        # (The decoder's bias holds the residual rounded to float32: 1e-5 is far below the roles' difference.)
        delta = pose_vector_to_matrix(expected_residual(role, "se3")[None].double())
        want = (delta @ predicted[source])[:, :3]
        got = ops.motion_field_pose(outputs.motion_residuals[source][0], outputs.src_T_tgt[source])
        torch.testing.assert_close(got[:, 5, 7], want, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(got[:, 0, 0], want, rtol=1e-5, atol=1e-6)
