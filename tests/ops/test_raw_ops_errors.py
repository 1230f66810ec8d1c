"""Direct ``torch.ops.asanet.*`` calls refuse bad input as the Python wrappers do.

A bad shape, size or value raises ``ValueError`` and a bad dtype ``TypeError``; every message
starts with ``asanet.<op>: `` and names the argument. Where a wrapper hands its arguments to the
op unchanged, the two raise the same exception with the same message.
"""

import pytest
import torch

from asanet import ops
from asanet.ops import reference

raw = torch.ops.asanet


def image(*shape, dtype=torch.float32):
    return torch.rand(*shape, dtype=dtype)


def errors(shape=(2, 2, 4, 5), dtype=torch.float32):
    return [torch.rand(shape, dtype=dtype) for _ in range(5)]


K = torch.tensor([[5.0, 0, 3.0], [0, 5.0, 2.0], [0, 0, 1]])
POSE = torch.eye(4)[:3].expand(2, 3, 4)


def warp_arguments(**change):
    """The op takes src as a list of parts (one here: named "src" in messages, as the wrapper names a tensor)."""
    arguments = dict(src=[image(2, 3, 4, 6)], depth=image(2, 1, 4, 6) + 1, K=K, src_T_tgt=POSE, padding_mode="border")
    arguments.update(change)
    return arguments


def selection_arguments(**change):
    pe_rigid, pe_identity, pe_dynamic, ge_rigid, ge_dynamic = errors()
    arguments = dict(pe_rigid=pe_rigid, pe_identity=pe_identity, pe_dynamic=pe_dynamic, ge_rigid=ge_rigid,
                     ge_dynamic=ge_dynamic, eta=1.2)
    arguments.update(change)
    return arguments


# (wrapper, raw op, arguments, error, message start): the wrapper takes the arguments as they are.
SHARED_CASES = [
    (ops.ssim, raw.ssim, (image(1, 3, 4), image(1, 3, 4)), ValueError, "asanet.ssim: x must have 4 dimensions"),
    (ops.ssim, raw.ssim, (image(1, 3, 1, 5), image(1, 3, 1, 5)), ValueError, "asanet.ssim: x must be at least 2x2"),
    (ops.ssim, raw.ssim, (image(1, 3, 4, 5), image(1, 3, 4, 6)), ValueError, "asanet.ssim: y must have shape"),
    (ops.ssim, raw.ssim, (image(0, 3, 4, 5), image(0, 3, 4, 5)), ValueError, "asanet.ssim: x must not be empty"),
    (ops.ssim, raw.ssim, (torch.ones(1, 3, 4, 5, dtype=torch.int32), image(1, 3, 4, 5)), TypeError,
     "asanet.ssim: x must be float32 or float64"),
    (ops.ssim, raw.ssim, (image(1, 3, 4, 5), image(1, 3, 4, 5).half()), TypeError,
     "asanet.ssim: y must be float32 or float64"),
    (ops.ssim, raw.ssim, (image(1, 3, 4, 5), image(1, 3, 4, 5, dtype=torch.float64)), TypeError,
     "asanet.ssim: y has dtype torch.float64 but x has torch.float32"),
    (ops.photometric_error, raw.photometric_error, (image(1, 3, 4, 5), image(1, 3, 5, 5), 0.85), ValueError,
     "asanet.photometric_error: target must have shape"),
    (ops.photometric_error, raw.photometric_error, (image(1, 0, 4, 5), image(1, 0, 4, 5), 0.85), ValueError,
     "asanet.photometric_error: pred must not be empty"),
    (ops.photometric_error, raw.photometric_error, (image(1, 3, 4, 5), image(1, 3, 4, 5), 1.5), ValueError,
     "asanet.photometric_error: alpha must be a finite number in [0, 1], got 1.5"),
    (ops.photometric_error, raw.photometric_error, (image(1, 3, 4, 5), image(1, 3, 4, 5), float("nan")), ValueError,
     "asanet.photometric_error: alpha must be a finite number in [0, 1], got nan"),
    (ops.geometric_error, raw.geometric_error, (image(1, 2, 4, 5), image(1, 2, 4, 5)), ValueError,
     "asanet.geometric_error: z must have shape (*, 1, *, *)"),
    (ops.geometric_error, raw.geometric_error, (image(2, 1, 4, 5), image(1, 1, 4, 5)), ValueError,
     "asanet.geometric_error: interpolated_depth must have shape (2, 1, 4, 5)"),
    (ops.geometric_error, raw.geometric_error, (image(1, 1, 4, 5, dtype=torch.float64), image(1, 1, 4, 5)), TypeError,
     "asanet.geometric_error: interpolated_depth has dtype torch.float32"),
    (ops.motion_field_pose, raw.motion_field_pose, (image(1, 3, 4, 5), POSE[:1]), ValueError,
     "asanet.motion_field_pose: residual must have shape (*, 6, *, *)"),
    (ops.motion_field_pose, raw.motion_field_pose, (image(2, 6, 4, 5), POSE[:1]), ValueError,
     "asanet.motion_field_pose: src_T_tgt must have shape"),
    (ops.motion_field_pose, raw.motion_field_pose, (image(2, 6, 4, 5), POSE.double()), TypeError,
     "asanet.motion_field_pose: src_T_tgt has dtype torch.float64 but residual has torch.float32"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(src=[image(2, 3, 1, 6)]).values()), ValueError,
     "asanet.inverse_warp: src must be at least 2x2"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(src=[]).values()), ValueError,
     "asanet.inverse_warp: src must be a tensor or a non-empty sequence of tensors, got an empty sequence"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 1, 4, 5)]).values()),
     ValueError, "asanet.inverse_warp: src[1] must have shape (2, *, 4, 6) (B, *, H, W) like src[0]"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 1, 4)]).values()),
     ValueError, "asanet.inverse_warp: src[1] must have 4 dimensions"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 0, 4, 6)]).values()),
     ValueError, "asanet.inverse_warp: src[1] must not be empty"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(src=[image(2, 3, 1, 6), image(2, 1, 1, 6)]).values()),
     ValueError, "asanet.inverse_warp: src[0] must be at least 2x2"),
    (ops.inverse_warp, raw.inverse_warp,
     tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 1, 4, 6, dtype=torch.float64)]).values()), TypeError,
     "asanet.inverse_warp: src[1] has dtype torch.float64 but src[0] has torch.float32"),
    (ops.inverse_warp, raw.inverse_warp,
     tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 1, 4, 6)], depth=image(2, 1, 4, 6).double()).values()),
     TypeError, "asanet.inverse_warp: depth has dtype torch.float64 but src[0] has torch.float32"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(depth=image(2, 1, 4, 5)).values()), ValueError,
     "asanet.inverse_warp: depth must have shape (2, 1, 4, 6)"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(depth=image(2, 1, 4, 6, dtype=torch.float64)).values()),
     TypeError, "asanet.inverse_warp: depth has dtype torch.float64 but src has torch.float32"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(K=torch.eye(4)).values()), ValueError,
     "asanet.inverse_warp: K must have shape (3, 3)"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(K=torch.eye(3).expand(3, 3, 3)).values()), ValueError,
     "asanet.inverse_warp: K must have shape (2, 3, 3)"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(K=torch.zeros(3, 3)).values()), ValueError,
     "asanet.inverse_warp: K must be invertible, got determinant(s) [0.0, 0.0]"),
    (ops.inverse_warp, raw.inverse_warp,
     tuple(warp_arguments(K=torch.stack([torch.eye(3), torch.diag(torch.tensor([1.0, 2.0, 0.0]))])).values()),
     ValueError, "asanet.inverse_warp: K must be invertible, got determinant(s) [1.0, 0.0]"),
    (ops.inverse_warp, raw.inverse_warp,
     tuple(warp_arguments(K=torch.tensor([[float("inf"), 0, 3.0], [0, 5.0, 2.0], [0, 0, 1]])).values()),
     ValueError, "asanet.inverse_warp: K must hold finite values (no NaN or infinity)"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(src_T_tgt=torch.eye(4)[:3]).values()), ValueError,
     "asanet.inverse_warp: src_T_tgt must have 3 or 5 dimensions"),
    (ops.inverse_warp, raw.inverse_warp, tuple(warp_arguments(padding_mode="reflection").values()), ValueError,
     "asanet.inverse_warp: padding_mode must be one of ('border', 'zeros'), got 'reflection'"),
    (ops.inverse_warp_geometric, raw.inverse_warp_geometric,
     tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 3, 4, 6)]).values()), ValueError,
     "asanet.inverse_warp_geometric: the last part of src, src[1], must be the source depth (B, 1, H, W), "
     "got [2, 3, 4, 6]"),
    (ops.inverse_warp_geometric, raw.inverse_warp_geometric, tuple(warp_arguments().values()), ValueError,
     "asanet.inverse_warp_geometric: the last part of src, src, must be the source depth (B, 1, H, W)"),
    (ops.inverse_warp_geometric, raw.inverse_warp_geometric,
     tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 1, 4, 5)]).values()), ValueError,
     "asanet.inverse_warp_geometric: src[1] must have shape (2, *, 4, 6) (B, *, H, W) like src[0]"),
    (ops.inverse_warp_geometric, raw.inverse_warp_geometric,
     tuple(warp_arguments(src=[image(2, 1, 4, 6)], K=torch.zeros(3, 3)).values()), ValueError,
     "asanet.inverse_warp_geometric: K must be invertible"),
    (ops.auto_select, raw.auto_select, tuple(selection_arguments(pe_rigid=torch.rand(2, 0, 4, 5)).values()),
     ValueError, "asanet.auto_select: pe_rigid must not be empty"),
    (ops.auto_select, raw.auto_select, tuple(selection_arguments(pe_identity=torch.rand(2, 3, 4, 5)).values()),
     ValueError, "asanet.auto_select: pe_identity must have shape (2, 2, 4, 5)"),
    (ops.auto_select, raw.auto_select,
     tuple(selection_arguments(ge_rigid=torch.ones(2, 2, 4, 5, dtype=torch.int32)).values()),
     TypeError, "asanet.auto_select: ge_rigid must be float32 or float64"),
    (ops.auto_select, raw.auto_select, tuple(selection_arguments(ge_dynamic=torch.rand(2, 2, 4, 5).double()).values()),
     TypeError, "asanet.auto_select: ge_dynamic has dtype torch.float64"),
    (ops.auto_select, raw.auto_select, tuple(selection_arguments(ge_rigid=None).values()), ValueError,
     "asanet.auto_select: ge_dynamic needs ge_rigid and pe_dynamic"),
    (ops.auto_select, raw.auto_select, tuple(selection_arguments(ge_dynamic=None).values()), ValueError,
     "asanet.auto_select: ge_dynamic must be given when pe_dynamic and ge_rigid are"),
    (ops.auto_select, raw.auto_select, tuple(selection_arguments(eta=-1.5).values()), ValueError,
     "asanet.auto_select: eta must be a positive finite number, got -1.5"),
    (ops.auto_select, raw.auto_select, tuple(selection_arguments(eta=float("inf")).values()), ValueError,
     "asanet.auto_select: eta must be a positive finite number, got inf"),
]


@pytest.mark.parametrize("wrapper, op, arguments, error, start", SHARED_CASES)
def test_raw_op_raises_what_the_wrapper_raises(wrapper, op, arguments, error, start):
    with pytest.raises(error) as from_op:
        op(*arguments)
    with pytest.raises(error) as from_wrapper:
        wrapper(*arguments)
    assert str(from_op.value).startswith(start), str(from_op.value)
    assert str(from_op.value).split("\n")[0] == str(from_wrapper.value)


def test_raw_auto_select_refuses_zero_sources():
    """S = 0 has no minimum: the backward and the reference refuse it, and so does the op."""
    empty = torch.rand(2, 0, 4, 5)
    with pytest.raises(ValueError, match="asanet.auto_select: pe_rigid must not be empty"):
        raw.auto_select(empty, None, None, None, None, 1.2)
    with pytest.raises(ValueError, match="asanet._auto_select_backward: sources must be in"):
        raw._auto_select_backward(torch.rand(2, 1, 4, 5), torch.rand(0), torch.zeros(2, 1, 4, 5, dtype=torch.int32),
                                 0, [True, False, False, False])
    with pytest.raises((ValueError, IndexError, RuntimeError)):
        reference.auto_select(empty)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_pe_dynamic_and_ge_rigid_need_ge_dynamic_everywhere(dtype):
    """M_dyn takes both ge terms or neither: wrapper, op and reference all refuse one alone."""
    pe_rigid, pe_identity, pe_dynamic, ge_rigid, _ = errors(dtype=dtype)
    message = "asanet.auto_select: ge_dynamic must be given when pe_dynamic and ge_rigid are"
    with pytest.raises(ValueError, match=message):
        ops.auto_select(pe_rigid, pe_identity, pe_dynamic, ge_rigid)
    with pytest.raises(ValueError, match=message):
        raw.auto_select(pe_rigid, pe_identity, pe_dynamic, ge_rigid, None, 1.2)
    with pytest.raises(ValueError, match=message):
        reference.auto_select(pe_rigid, pe_identity, pe_dynamic, ge_rigid)


def test_reference_refuses_ge_dynamic_without_its_partners():
    pe_rigid, _, pe_dynamic, ge_rigid, ge_dynamic = errors()
    for arguments in ((pe_rigid, None, None, ge_rigid, ge_dynamic), (pe_rigid, None, pe_dynamic, None, ge_dynamic)):
        with pytest.raises(ValueError, match="asanet.auto_select: ge_dynamic needs ge_rigid and pe_dynamic"):
            reference.auto_select(*arguments)


RAW_ONLY_CASES = [
    (raw.inverse_warp, tuple(warp_arguments(src_T_tgt=torch.zeros(2, 4, 6, 2, 4)).values()), ValueError,
     "asanet.inverse_warp: src_T_tgt must have shape (2, 4, 6, 3, 4)"),
    # The ops take 3x4 poses only (the wrapper drops the last row of a 4x4).
    (raw.inverse_warp, tuple(warp_arguments(src_T_tgt=torch.eye(4).expand(2, 4, 4)).values()), ValueError,
     "asanet.inverse_warp: src_T_tgt must have shape (2, 3, 4)"),
    (raw._inverse_warp_backward,
     ([image(2, 3, 4, 6)], torch.rand(0), torch.rand(0)) + tuple(warp_arguments(K=torch.zeros(3, 3)).values())
     + ([True, True, True],), ValueError, "asanet._inverse_warp_backward: K must be invertible"),
    (raw._inverse_warp_backward,
     ([image(2, 3, 4, 5)], torch.rand(0), torch.rand(0)) + tuple(warp_arguments().values()) + ([True, True, True],),
     ValueError, "asanet._inverse_warp_backward: grad_warped must have shape (2, 3, 4, 6)"),
    (raw._inverse_warp_backward,
     ([torch.rand(0), image(2, 2, 4, 6)], torch.rand(0), torch.rand(0))
     + tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 1, 4, 6)]).values()) + ([True, True, True, True],),
     ValueError, "asanet._inverse_warp_backward: grad_warped[1] must have shape (2, 1, 4, 6)"),
    (raw._inverse_warp_backward,
     ([torch.rand(0), torch.rand(0)], torch.rand(0), torch.rand(0)) + tuple(warp_arguments().values())
     + ([True, True, True],), ValueError,
     "asanet._inverse_warp_backward: grad_warped must hold one gradient per part of src (1), got 2"),
    (raw._inverse_warp_backward,
     ([torch.rand(0)], torch.rand(0), torch.rand(0)) + tuple(warp_arguments().values()) + ([True, True],),
     ValueError, "asanet._inverse_warp_backward: output_mask must hold one entry per part of src, then depth and "
     "src_T_tgt (3), got 2"),
    (raw._inverse_warp_backward,
     ([torch.rand(0)], image(2, 2, 4, 6, dtype=torch.float64), torch.rand(0)) + tuple(warp_arguments().values())
     + ([True, True, True],), TypeError, "asanet._inverse_warp_backward: grad_coords has dtype torch.float64"),
    (raw._inverse_warp_geometric_backward,
     ([torch.rand(0), torch.rand(0)], image(2, 1, 4, 5), image(2, 1, 4, 6))
     + tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 1, 4, 6)]).values()) + ([True, True, True, True],),
     ValueError, "asanet._inverse_warp_geometric_backward: grad_geometric_error must have shape (2, 1, 4, 6)"),
    (raw._inverse_warp_geometric_backward,
     ([torch.rand(0), torch.rand(0)], image(2, 1, 4, 6), image(2, 2, 4, 6))
     + tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 1, 4, 6)]).values()) + ([True, True, True, True],),
     ValueError, "asanet._inverse_warp_geometric_backward: sampled_depth must have shape (2, 1, 4, 6)"),
    (raw._inverse_warp_geometric_backward,
     ([torch.rand(0), torch.rand(0)], image(2, 1, 4, 6), image(2, 1, 4, 6))
     + tuple(warp_arguments(src=[image(2, 3, 4, 6), image(2, 2, 4, 6)]).values()) + ([True, True, True, True],),
     ValueError, "asanet._inverse_warp_geometric_backward: the last part of src, src[1], must be the source depth"),
    (raw._ssim_backward, (image(1, 3, 4, 4), image(1, 3, 4, 5), image(1, 3, 4, 5), [True, True]), ValueError,
     "asanet._ssim_backward: grad must have shape (1, 3, 4, 5)"),
    (raw._ssim_backward, (image(1, 3, 4, 5).double(), image(1, 3, 4, 5), image(1, 3, 4, 5), [True, True]), TypeError,
     "asanet._ssim_backward: grad has dtype torch.float64 but x has torch.float32"),
    (raw._photometric_error_backward, (image(1, 3, 4, 5), image(1, 3, 4, 5), image(1, 3, 4, 5), 0.85, [True, True]),
     ValueError, "asanet._photometric_error_backward: grad must have shape (1, 1, 4, 5)"),
    (raw._photometric_error_backward, (image(1, 1, 4, 5), image(1, 3, 4, 5), image(1, 3, 4, 5), -0.5, [True, True]),
     ValueError, "asanet._photometric_error_backward: alpha must be a finite number in [0, 1]"),
    (raw._motion_field_pose_backward, (image(2, 4, 5, 3, 3), image(2, 6, 4, 5), POSE, [True, True]), ValueError,
     "asanet._motion_field_pose_backward: grad must have shape (2, 4, 5, 3, 4)"),
    (raw._motion_field_pose_backward, (image(2, 4, 5, 3, 4).double(), image(2, 6, 4, 5), POSE, [True, True]),
     TypeError, "asanet._motion_field_pose_backward: grad has dtype torch.float64 but residual has torch.float32"),
    (raw._geometric_error_backward, (image(1, 1, 4, 5).half(), image(1, 1, 4, 5), image(1, 1, 4, 5), [True, True]),
     TypeError, "asanet._geometric_error_backward: grad has dtype torch.float16"),
    (raw.auto_select, tuple(selection_arguments(pe_rigid=torch.rand(1, (1 << 14) + 1, 1, 1), pe_identity=None,
                                                pe_dynamic=None, ge_rigid=None, ge_dynamic=None).values()),
     ValueError, "asanet.auto_select: pe_rigid must have at most 16384 sources"),
    (raw._auto_select_backward, (torch.rand(2, 1, 4, 5), torch.rand(0), torch.zeros(2, 1, 4, 5), 2, [True] * 4),
     TypeError, "asanet._auto_select_backward: route must be int32, got torch.float32"),
    (raw._auto_select_backward,
     (torch.rand(2, 1, 4, 4), torch.rand(0), torch.zeros(2, 1, 4, 5, dtype=torch.int32), 2, [True] * 4),
     ValueError, "asanet._auto_select_backward: grad_pe must have shape (2, 1, 4, 5)"),
    (raw._auto_select_backward,
     (torch.rand(2, 1, 4, 5), torch.rand(2, 1, 4, 5).double(), torch.zeros(2, 1, 4, 5, dtype=torch.int32), 2,
      [True] * 4), TypeError, "asanet._auto_select_backward: grad_ge has dtype torch.float64 but grad_pe has"),
]


@pytest.mark.parametrize("op, arguments, error, start", RAW_ONLY_CASES)
def test_raw_op_raises_value_and_type_errors(op, arguments, error, start):
    with pytest.raises(error) as raised:
        op(*arguments)
    assert str(raised.value).startswith(start), str(raised.value)


def test_a_singular_K_with_large_entries_is_refused_by_the_wrapper_and_the_raw_op():
    """Its determinant's round-off (LU in the wrapper, cofactors in C++) exceeds 1e-12; relative to
    the product of the row lengths it is tiny, so both refuse it (they may print other round-offs)."""
    K = torch.tensor([[270.3, 2.1, 13.7], [0, 190.0, 4.4], [270.3, 2.1, 13.7]])
    for function in (ops.inverse_warp, raw.inverse_warp):
        with pytest.raises(ValueError, match=r"asanet.inverse_warp: K must be invertible, got determinant\(s\)"):
            function(*warp_arguments(K=K).values())
