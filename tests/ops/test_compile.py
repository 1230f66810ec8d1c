"""torch.compile(fullgraph=True) traces all the fused operators and matches eager mode."""

import torch
import torch._functorch.config
import torch._inductor.config

from asanet import ops


def view_synthesis_objective(src, depth, K, src_T_tgt, target):
    """One source's view-synthesis loss through every fused operator (docs/operators.md)."""
    warped, _, z, _ = ops.inverse_warp(src, depth, K, src_T_tgt, "zeros")
    image, interpolated_depth = warped[:, :3], warped[:, 3:]
    pe_rigid = ops.photometric_error(image, target)
    pe_identity = ops.photometric_error(src[:, :3], target)
    ge_rigid = ops.geometric_error(z, interpolated_depth)
    structure = ops.ssim(image, target).mean()
    selection = ops.auto_select(pe_rigid, pe_identity, ge_rigid=ge_rigid)
    return selection.pe.mean() + 0.1 * selection.ge.mean() + 0.01 * structure


def test_compiled_objective_matches_eager(make_pose, make_intrinsics):
    torch._dynamo.reset()
    generator = torch.Generator().manual_seed(0)
    height, width = 12, 16
    src = torch.rand(2, 4, height, width, dtype=torch.float64, generator=generator)
    src[:, 3] = 2 + 3 * src[:, 3]  # the fourth channel is the source depth
    depth = 2 + 3 * torch.rand(2, 1, height, width, dtype=torch.float64, generator=generator)
    K = make_intrinsics(height, width, torch.float64)
    src_T_tgt = make_pose((2,), torch.float64, generator=generator)
    target = torch.rand(2, 3, height, width, dtype=torch.float64, generator=generator)

    def run(function):
        leaves = [t.clone().requires_grad_() for t in (src, depth, src_T_tgt)]
        loss = function(leaves[0], leaves[1], K, leaves[2], target)
        return [loss, *torch.autograd.grad(loss, leaves)]

    compiled = torch.compile(view_synthesis_objective, fullgraph=True, backend="inductor")
    # No on-disk compile caches: a cached graph from an older build of the ops (another schema)
    # would be replayed instead of tracing the ops as they are now.
    with torch._inductor.config.patch(fx_graph_cache=False), torch._functorch.config.patch(enable_autograd_cache=False):
        traced_results = run(compiled)
    for eager, traced in zip(run(view_synthesis_objective), traced_results):
        torch.testing.assert_close(traced, eager, rtol=1e-10, atol=1e-12)
