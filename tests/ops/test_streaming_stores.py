"""Streaming stores (csrc/ops/common/streaming_store.h): outputs of 4 MB and more are written around
the cache. They change how values are stored, never which: with ASANET_STREAMING_STORES=0 (plain
stores) every output and gradient is bitwise the same. Widths that are not a multiple of the
vector leave rows whose start is not aligned (stored plainly) between aligned ones (streamed),
and row tails shorter than a vector. The plain stores are the ones the reference tests check (at
sizes below 4 MB), so equality here carries their correctness over.

Marked ``reference``: tests/ops/test_generic_kernels.py runs them again with the AVX2 (256-bit
streaming stores) and the generic (none) builds.
"""

import contextlib
import os

import pytest
import torch

from asanet import ops
from asanet.ops import reference
from op_testing import TOLERANCE, assert_all_close, assert_close, image_pair, reference_gradients, warp_inputs

#: kStreamingBytes of streaming_store.h.
STREAMING_BYTES = 4 << 20


@contextlib.contextmanager
def plain_stores():
    """The kernels called in the block store plainly (the variable is read at every call)."""
    previous = os.environ.get("ASANET_STREAMING_STORES")
    os.environ["ASANET_STREAMING_STORES"] = "0"
    try:
        yield
    finally:
        if previous is None:
            del os.environ["ASANET_STREAMING_STORES"]
        else:
            os.environ["ASANET_STREAMING_STORES"] = previous


def streamed_and_plain(compute):
    """``compute()`` (a list of tensors) with streaming stores allowed, then with plain stores."""
    assert os.environ.get("ASANET_STREAMING_STORES") is None
    streamed = compute()
    with plain_stores():
        plain = compute()
    return streamed, plain


def assert_bitwise_equal(streamed, plain):
    assert len(streamed) == len(plain)
    for index, (got, expected) in enumerate(zip(streamed, plain)):
        assert torch.equal(got, expected), index


def warp_results(src, depth, K, pose, weights, parts=None):
    """Outputs and gradients of one warp (``parts``: channel split of src into a sequence)."""
    leaves = [tensor.detach().clone().requires_grad_() for tensor in (src, depth, pose)]
    source = leaves[0] if parts is None else leaves[0].split(parts, dim=1)
    warped, coords, z, valid = ops.inverse_warp(source, leaves[1], K, leaves[2])
    warped = warped if parts is None else torch.cat(warped, 1)
    loss = (warped.nan_to_num() * weights).sum() + z.sum() + 1e-3 * coords.nan_to_num().sum()
    return [warped.detach(), coords, z, valid, *torch.autograd.grad(loss, leaves)]


@pytest.mark.reference
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("width", [512, 517])
def test_inverse_warp_streamed_outputs_are_the_plain_ones(dtype, width):
    height = 256 if dtype == torch.float32 else 130
    src, depth, K, pose = warp_inputs(dtype, channels=4, height=height, width=width)
    output_bytes = (src.shape[1] + 4) * depth.numel() * src.element_size()
    assert output_bytes >= STREAMING_BYTES
    weights = torch.randn(src.shape, dtype=dtype, generator=torch.Generator().manual_seed(3))
    for parts in (None, [3, 1]):
        streamed, plain = streamed_and_plain(lambda: warp_results(src, depth, K, pose, weights, parts))
        assert_bitwise_equal(streamed, plain)


@pytest.mark.reference
def test_inverse_warp_streamed_depth_gradients_are_the_plain_ones():
    """As training warps: the image without gradient, the source depth (a plane of its own in the
    backward) and the target depth with one, 8.5 MB of gradients in all."""
    src, depth, K, pose = warp_inputs(torch.float32, channels=4, height=530, width=1003)
    image, source_depth = src[:, :3], src[:, 3:]
    assert 2 * depth.numel() * depth.element_size() >= STREAMING_BYTES

    def compute():
        leaves = [tensor.detach().clone().requires_grad_() for tensor in (source_depth, depth, pose)]
        (warped_image, warped_depth), _, z, _ = ops.inverse_warp((image, leaves[0]), leaves[1], K, leaves[2])
        loss = warped_image.nan_to_num().sum() + (warped_depth.nan_to_num() * z).sum()
        return [warped_image.detach(), warped_depth.detach(), *torch.autograd.grad(loss, leaves)]

    streamed, plain = streamed_and_plain(compute)
    assert_bitwise_equal(streamed, plain)


def image_gradients(function, first, second, grad_output):
    leaves = [tensor.detach().clone().requires_grad_() for tensor in (first, second)]
    output = function(*leaves)
    return [output.detach(), *torch.autograd.grad(output, leaves, grad_output)]


@pytest.mark.reference
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("width", [1000, 1003, 1024])
@pytest.mark.parametrize("op", ["photometric_error", "ssim"])
def test_ssim_and_photometric_streamed_gradients_are_the_plain_ones(dtype, width, op):
    """Rows of 1000 and 1003 columns run the backward in three strips that start inside a vector;
    rows of 1024 (float32, AVX-512) in registers (ssim_window.h rows_in_registers)."""
    # 180 rows: just over STREAMING_BYTES in float32 (the float64 evaluation that float32 results
    # are held to is the costly part of the test).
    first, second = image_pair((2, 3, 180, width), dtype, seed=4)
    assert first.numel() * first.element_size() >= STREAMING_BYTES
    function, reference_function = getattr(ops, op), getattr(reference, op)
    grad_output = torch.randn(function(first, second).shape, dtype=dtype, generator=torch.Generator().manual_seed(5))
    streamed, plain = streamed_and_plain(lambda: image_gradients(function, first, second, grad_output))
    assert_bitwise_equal(streamed, plain)
    # One gradient alone (photometric_error's pe in training: the target is data) streams as well.
    for index in (1, 2):
        def one_gradient(index=index):
            leaves = [first.detach().clone(), second.detach().clone()]
            leaves[index - 1].requires_grad_()
            return list(torch.autograd.grad(function(*leaves), leaves[index - 1], grad_output))

        alone_streamed, alone_plain = streamed_and_plain(one_gradient)
        assert_bitwise_equal(alone_streamed, alone_plain)
        assert torch.equal(alone_streamed[0], streamed[index])
    expected, exact = reference_gradients(reference_function, first, second, grad_output)
    for got, want, exactly in zip(streamed, expected, exact):
        assert_close(got, want, dtype, relative_to=want, rtol=TOLERANCE[dtype], exact=exactly)


@pytest.mark.reference
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_auto_select_streamed_outputs_are_the_plain_ones(dtype):
    """auto_select streams the outputs the next op does not read (auto_mask, the two index maps and
    the route its backward reads back); pe and ge stay plain. The gradients go through the route."""
    generator = torch.Generator().manual_seed(6)
    shape = (2, 2, 300, 304)
    errors = [torch.rand(shape, dtype=dtype, generator=generator) for _ in range(3)]
    pixels = shape[0] * shape[2] * shape[3]
    assert pixels * (torch.finfo(dtype).bits // 8 + 8 + 8 + 4) >= STREAMING_BYTES

    def compute():
        pe_rigid, ge_rigid = (errors[index].clone().requires_grad_() for index in (0, 2))
        selection = ops.auto_select(pe_rigid, errors[1], ge_rigid=ge_rigid)
        outputs = [selection.pe, selection.ge, selection.auto_mask, selection.pe_index, selection.ge_index]
        weights = torch.rand(selection.pe.shape, dtype=dtype, generator=torch.Generator().manual_seed(7))
        loss = (weights * selection.pe).sum() + (weights * selection.ge).sum()
        return [output.detach() for output in outputs] + list(torch.autograd.grad(loss, (pe_rigid, ge_rigid)))

    streamed, plain = streamed_and_plain(compute)
    assert_bitwise_equal(streamed, plain)


@pytest.mark.reference
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_geometric_error_streamed_gradients_are_the_plain_ones(dtype):
    """Both gradients (4 MB together) stream; each alone too, and is the one computed with the other."""
    generator = torch.Generator().manual_seed(8)
    shape = (2, 1, 384, 700) if dtype == torch.float32 else (2, 1, 192, 700)
    z, depth = (1 + 30 * torch.rand(shape, dtype=dtype, generator=generator) for _ in range(2))
    grad_output = torch.randn(shape, dtype=dtype, generator=generator)
    assert 2 * z.numel() * z.element_size() >= STREAMING_BYTES
    streamed, plain = streamed_and_plain(lambda: image_gradients(ops.geometric_error, z, depth, grad_output))
    assert_bitwise_equal(streamed, plain)
    assert_all_close(streamed, *reference_gradients(reference.geometric_error, z, depth, grad_output), dtype)
