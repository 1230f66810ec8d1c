"""asanet.ops.inverse_warp_geometric: the warp and the geometric error of paper eq. 5 in one pass,
bitwise the warp followed by the geometric_error op on the CPU, in values and gradients; its
refusals; opcheck of its backward op. (Against the reference, gradcheck and opcheck of the forward:
test_op_samples.py.)"""

import pytest
import torch

from asanet import ops
from op_testing import threads, warp_inputs

SIZES = [(5, 6), (13, 37), (4, 70)]  # vector tails, several vectors a row, AVX-512's 16 lanes


def composed_and_fused(dtype, pose_kind, padding_mode, image_grad, use_sampled_depth, height, width):
    """Outputs and gradients of inverse_warp then geometric_error, and of inverse_warp_geometric,
    on (image, source depth) parts; the loss weighs the image, the error and, with
    ``use_sampled_depth``, the sampled depth too (its gradient then adds to the error's)."""
    src, depth, K, pose = warp_inputs(dtype, pose_kind, batch=3, channels=3, height=height, width=width)
    generator = torch.Generator().manual_seed(4)
    source_depth = 1 + 20 * torch.rand(depth.shape, dtype=dtype, generator=generator)
    image_weights = torch.randn(src.shape, dtype=dtype, generator=generator)
    error_weights = torch.randn(depth.shape, dtype=dtype, generator=generator)

    def run(fused):
        leaves = [src.clone().requires_grad_(image_grad), source_depth.clone().requires_grad_(),
                  depth.clone().requires_grad_(), pose.clone().requires_grad_()]
        parts = (leaves[0], leaves[1])
        if fused:
            (image, sampled_depth), error = ops.inverse_warp_geometric(parts, leaves[2], K, leaves[3], padding_mode)
        else:
            (image, sampled_depth), _, z, _ = ops.inverse_warp(parts, leaves[2], K, leaves[3], padding_mode)
            error = ops.geometric_error(z, sampled_depth)
        loss = (image * image_weights).sum() + (error * error_weights).sum()
        if use_sampled_depth:
            loss = loss + 0.01 * sampled_depth.sum()
        wanted = [leaf for leaf in leaves if leaf.requires_grad]
        return [image.detach(), sampled_depth.detach(), error.detach(), *torch.autograd.grad(loss, wanted)]

    return run(False), run(True)


@pytest.mark.isa
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("pose_kind, padding_mode", [("global", "border"), ("per_pixel", "zeros")])
@pytest.mark.parametrize("height, width", SIZES)
@pytest.mark.parametrize("image_grad", [False, True])
def test_equals_the_warp_then_the_geometric_error_bitwise(dtype, pose_kind, padding_mode, height, width, image_grad):
    for thread_count in (1, 2):
        with threads(thread_count):
            composed, fused = composed_and_fused(dtype, pose_kind, padding_mode, image_grad, False, height, width)
        for index, (expected, actual) in enumerate(zip(composed, fused)):
            torch.testing.assert_close(actual, expected, rtol=0, atol=0, equal_nan=True, msg=f"result {index}")


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_a_sampled_depth_used_beside_the_error_adds_its_gradient(dtype):
    """The sampled depth's own gradient and the error's reach the source depth together: as
    autograd sums them for the composition (the two sums round alike but need not be bitwise)."""
    composed, fused = composed_and_fused(dtype, "global", "border", True, True, 13, 37)
    for index, (expected, actual) in enumerate(zip(composed, fused)):
        tolerance = 1e-5 if dtype == torch.float32 else 1e-12
        torch.testing.assert_close(actual, expected, rtol=tolerance, atol=tolerance, equal_nan=True,
                                   msg=f"result {index}")


def test_only_the_error_used():
    """No gradient for the samples: the error's alone flows back (the warped parts' gradients
    reach the op as empty tensors)."""
    src, depth, K, pose = warp_inputs(torch.float64, "global", channels=1)
    source_depth = (1 + 4 * src).requires_grad_()
    depth = depth.clone().requires_grad_()
    _, error = ops.inverse_warp_geometric(source_depth, depth, K, pose)
    fused = torch.autograd.grad(error.sum(), [source_depth, depth])
    warp = ops.inverse_warp(source_depth, depth, K, pose)
    composed = torch.autograd.grad(ops.geometric_error(warp.z, warp.warped).sum(), [source_depth, depth])
    for actual, expected in zip(fused, composed):
        assert torch.equal(actual, expected)


def test_a_tensor_src_is_the_source_depth_alone():
    src, depth, K, pose = warp_inputs(torch.float32, "global", channels=1)
    result = ops.inverse_warp_geometric(src + 1, depth, K, pose)
    assert isinstance(result.warped, torch.Tensor) and result.geometric_error.shape == depth.shape
    parts = ops.inverse_warp_geometric((src, src + 1), depth, K, pose)
    assert isinstance(parts.warped, tuple) and len(parts.warped) == 2


@pytest.mark.parametrize("raw", [False, True])
def test_a_last_part_that_is_not_a_depth_is_refused(raw):
    src, depth, K, pose = warp_inputs(torch.float32, "global", channels=3)
    pattern = r"asanet.inverse_warp_geometric: the last part of src, src\[1\], must be the source depth " \
              r"\(B, 1, H, W\), got \[2, 3, 7, 9\]"
    with pytest.raises(ValueError, match=pattern):
        if raw:
            torch.ops.asanet.inverse_warp_geometric([src, src], depth, K, pose, "border")
        else:
            ops.inverse_warp_geometric((src, src), depth, K, pose)


def test_other_bad_inputs_get_the_warps_messages():
    src, depth, K, pose = warp_inputs(torch.float32, "global", channels=3)
    with pytest.raises(ValueError, match=r"asanet.inverse_warp_geometric: depth must have shape \(2, 1, 7, 9\)"):
        ops.inverse_warp_geometric((src, depth), depth[:1], K, pose)
    with pytest.raises(ValueError, match="padding_mode must be one of"):
        ops.inverse_warp_geometric((src, depth), depth, K, pose, "reflect")


@pytest.mark.parametrize("pose_kind, padding_mode, case", [
    ("global", "border", "image and error"), ("global", "border", "every output"),
    ("per_pixel", "zeros", "error alone"), ("per_pixel", "zeros", "no error"),
])
def test_opcheck_backward(pose_kind, padding_mode, case):
    src, depth, K, pose = warp_inputs(torch.float64, pose_kind, height=5, width=6)
    parts = [src, 1 + depth.flip(-1)]
    (image, sampled_depth), error = ops.inverse_warp_geometric(parts, depth, K, pose)
    grad_image, grad_sampled, grad_error = (torch.randn_like(t) for t in (image, sampled_depth, error))
    empty = src.new_empty((0,))  # a gradient of zeros
    grads, grad_of_error, output_mask = {  # the warped parts' gradients, the error's, output_mask
        "image and error": ([grad_image, empty], grad_error, [False, True, True, True]),
        "every output": ([grad_image, grad_sampled], grad_error, [True, True, True, True]),
        "error alone": ([empty, empty], grad_error, [False, True, False, True]),
        "no error": ([grad_image, empty], empty, [True, True, True, True]),
    }[case]
    torch.library.opcheck(
        torch.ops.asanet._inverse_warp_geometric_backward.default,
        (grads, grad_of_error, sampled_depth, parts, depth, K.expand(2, 3, 3), pose, padding_mode, output_mask),
    )
