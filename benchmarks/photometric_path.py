"""The photometric path: one scale of the view-synthesis objective through every fused operator
(docs/operators.md), the workload of ``bench_ops.py``'s "photometric path" rows. The compile test
(tests/ops/test_compile.py) runs it too, so what is timed is what is checked to trace.
"""

from __future__ import annotations

import torch

from asanet.losses import map_mean


def view_synthesis_objective(
    implementation, source, source_depth, target, target_depth, K, src_T_tgt, *,
    sources=1, padding_mode="border", ssim_weight=0.0, separate_depth=False,
):
    """One scale of the view-synthesis loss through every fused operator (docs/operators.md,
    putting them together), with ``implementation`` ``asanet.ops`` or ``asanet.ops.reference``.

    The pairs are stacked along the batch, ``sources`` per target (pair ``b * sources + s``):
    warp of ``[source, source depth]`` (C = 4) into the target and geometric error
    ``|z - D'| / (z + D')`` of its ``z`` and sampled depth ``D'`` (with ``separate_depth``, the
    sequence ``(source, source depth)`` through ``inverse_warp_geometric``, which gives both, as
    the training objective warps them), photometric error of the warped and of the unwarped
    (identity) source, auto-select over the sources, ``L_pe + 0.1 L_ge`` (plus ``ssim_weight``
    times the mean SSIM).
    """
    if separate_depth:
        (image, _), ge_rigid = implementation.inverse_warp_geometric(
            (source, source_depth), target_depth, K, src_T_tgt, padding_mode)
    else:
        warped, _, z, _ = implementation.inverse_warp(torch.cat([source, source_depth], 1), target_depth, K,
                                                      src_T_tgt, padding_mode)
        image, interpolated_depth = warped.split([3, 1], dim=1)
    pe_rigid = implementation.photometric_error(image, target)
    with torch.no_grad():
        pe_identity = implementation.photometric_error(source, target)
    if not separate_depth:
        ge_rigid = implementation.geometric_error(z, interpolated_depth)

    def by_source(per_pair):  # (B*S, 1, H, W) -> (B, S, H, W), a view
        return per_pair.reshape(-1, sources, *per_pair.shape[-2:])

    selection = implementation.auto_select(by_source(pe_rigid), by_source(pe_identity), ge_rigid=by_source(ge_rigid))
    loss = map_mean(selection.pe) + 0.1 * map_mean(selection.ge)  # as the objective takes the means
    if ssim_weight:
        loss = loss + ssim_weight * implementation.ssim(image, target).mean()
    return loss
