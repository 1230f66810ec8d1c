"""``asanet.ops.auto_select``: per-pixel ego-motion / motion-field choice and auto-mask
(docs/operators.md, auto_select)."""

from __future__ import annotations

from typing import Optional

import torch

from .._validation import check_real, check_same_device_and_dtype, check_shape, check_tensor
from . import reference
from ._dispatch import dispatch
from .types import AutoSelection

#: Sources the native kernel accepts: the int32 route it saves per pixel holds each selected
#: source in 14 bits.
MAX_SOURCES = 1 << 14


def auto_select(
    pe_rigid: torch.Tensor,
    pe_identity: Optional[torch.Tensor] = None,
    pe_dynamic: Optional[torch.Tensor] = None,
    ge_rigid: Optional[torch.Tensor] = None,
    ge_dynamic: Optional[torch.Tensor] = None,
    eta: float = 1.2,
) -> AutoSelection:
    """Auto-selecting rule of paper eq. 10-13 followed by Monodepth2's auto-mask.

    Per pixel and source ``s``:
    ``M_dyn[s] = [pe_rigid[s] > eta pe_dynamic[s]] * [ge_rigid[s] > eta ge_dynamic[s]]``;
    ``pe_sel[s] = M_dyn[s] ? pe_dynamic[s] : pe_rigid[s]`` (and ``ge_sel``);
    ``pe_min = min_s pe_sel``, ``ge_min = min_s ge_sel`` (ties go to the lowest ``s``);
    ``M_auto = [pe_min < min_s pe_identity[s]]``.

    Args:
        pe_rigid: ``(B, S, H, W)`` photometric error of the ego-motion (rigid) warp per source.
        pe_identity: ``(B, S, H, W)`` error of the unwarped sources; None disables the
            auto-mask (``auto_mask = 1``). Carries no gradient.
        pe_dynamic: ``(B, S, H, W)`` photometric error of the motion-field warp; None means no
            dynamic candidate: ``dynamic_mask`` is then a broadcast zero (stride 0, nothing
            written; ``.clone()`` it to write into it).
        ge_rigid: ``(B, S, H, W)`` geometric error of the rigid warp, or None.
        ge_dynamic: ``(B, S, H, W)`` geometric error of the motion-field warp; required when
            both ``pe_dynamic`` and ``ge_rigid`` are given, allowed only then.
        eta: margin of the dynamic test (paper: 1.2), a positive number.

    Returns:
        :class:`~asanet.ops.types.AutoSelection` ``(pe, ge, auto_mask, dynamic_mask, pe_index,
        ge_index)``; ``ge`` and ``ge_index`` are None without ``ge_rigid``. The masks carry no
        gradient; the gradient of ``pe``/``ge`` flows only into the selected entry.
    """
    op = "asanet.auto_select"
    errors = {"pe_rigid": pe_rigid, "pe_identity": pe_identity, "pe_dynamic": pe_dynamic, "ge_rigid": ge_rigid,
              "ge_dynamic": ge_dynamic}
    try:
        eta = check_real("eta", eta, 0, low_open=True, op=op)
    except (TypeError, ValueError):
        _check_errors(op, errors)  # the tensors' messages first, as the op gives them
        raise
    return dispatch(
        tuple(errors.values()), lambda: _check_errors(op, errors),
        native=lambda: _native_auto_select(pe_rigid, pe_identity, pe_dynamic, ge_rigid, ge_dynamic, eta),
        reference=lambda: reference.auto_select(pe_rigid, pe_identity, pe_dynamic, ge_rigid, ge_dynamic, eta),
    )


def _native_auto_select(pe_rigid, pe_identity, pe_dynamic, ge_rigid, ge_dynamic, eta: float) -> AutoSelection:
    """The CPU op, its outputs as :class:`~asanet.ops.types.AutoSelection` (see :func:`auto_select`)."""
    identity = pe_identity.detach() if pe_identity is not None else None
    pe, ge, auto_mask, dynamic_mask, pe_index, ge_index, _ = torch.ops.asanet.auto_select(
        pe_rigid, identity, pe_dynamic, ge_rigid, ge_dynamic, eta
    )
    if ge_rigid is None:
        ge = ge_index = None
    if pe_dynamic is None:
        dynamic_mask = pe.new_zeros(()).expand(pe_rigid.shape)
    return AutoSelection(pe, ge, auto_mask, dynamic_mask, pe_index, ge_index)


def _check_errors(op: str, errors: dict) -> None:
    """The error maps of :func:`auto_select`: ``(B, S, H, W)`` like ``pe_rigid``, one dtype and
    device, and the dynamic inputs given together as the rule needs them."""
    pe_rigid = errors["pe_rigid"]
    check_tensor("pe_rigid", pe_rigid, (4,), float32_or_float64=True, non_empty=True, op=op)
    for name, tensor in errors.items():
        if tensor is not None and name != "pe_rigid":
            check_tensor(name, tensor, (4,), float32_or_float64=True, non_empty=True, op=op)
            check_shape(name, tensor, tuple(pe_rigid.shape), "(B, S, H, W) like pe_rigid", op=op)
    check_same_device_and_dtype(list(errors.items()), op)
    reference.check_dynamic_inputs(errors["pe_dynamic"], errors["ge_rigid"], errors["ge_dynamic"])


@torch.library.register_fake("asanet::auto_select")
def _auto_select_fake(pe_rigid, pe_identity, pe_dynamic, ge_rigid, ge_dynamic, eta):
    batch, _, height, width = pe_rigid.shape
    single = pe_rigid.new_empty((batch, 1, height, width))
    index = pe_rigid.new_empty((batch, 1, height, width), dtype=torch.int64)
    if ge_rigid is None:
        ge, ge_index = pe_rigid.new_empty((0,)), pe_rigid.new_empty((0,), dtype=torch.int64)
    else:
        ge, ge_index = torch.empty_like(single), torch.empty_like(index)
    if pe_dynamic is None:
        dynamic_mask = pe_rigid.new_empty((0,))
    else:
        dynamic_mask = torch.empty_like(pe_rigid, memory_format=torch.contiguous_format)
    route = pe_rigid.new_empty((batch, 1, height, width), dtype=torch.int32)
    return single, ge, torch.empty_like(single), dynamic_mask, index, ge_index, route


@torch.library.register_fake("asanet::_auto_select_backward")
def _auto_select_backward_fake(grad_pe, grad_ge, route, sources, output_mask):
    batch, _, height, width = route.shape
    shape = (batch, sources, height, width)
    return tuple(grad_pe.new_empty(shape) if needed else grad_pe.new_empty((0,)) for needed in output_mask)
