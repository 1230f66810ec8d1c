"""torch.compile(fullgraph=True) traces all the fused operators and matches eager mode."""

import functools

import torch
import torch._functorch.config
import torch._inductor.config

from asanet import ops
from op_testing import intrinsics, random_pose, view_synthesis_objective


def test_compiled_objective_matches_eager():
    torch._dynamo.reset()
    generator = torch.Generator().manual_seed(0)
    height, width = 12, 16
    source = torch.rand(2, 3, height, width, dtype=torch.float64, generator=generator)
    source_depth = 2 + 3 * torch.rand(2, 1, height, width, dtype=torch.float64, generator=generator)
    target_depth = 2 + 3 * torch.rand(2, 1, height, width, dtype=torch.float64, generator=generator)
    K = intrinsics(height, width, torch.float64)
    src_T_tgt = random_pose((2,), torch.float64, generator=generator)
    target = torch.rand(2, 3, height, width, dtype=torch.float64, generator=generator)
    # Every operator, ssim too, with the zeros padding.
    objective = functools.partial(view_synthesis_objective, ops, padding_mode="zeros", ssim_weight=0.01)

    def run(function):
        leaves = [t.clone().requires_grad_() for t in (source, source_depth, target_depth, src_T_tgt)]
        loss = function(leaves[0], leaves[1], target, leaves[2], K, leaves[3])
        return [loss, *torch.autograd.grad(loss, leaves)]

    compiled = torch.compile(objective, fullgraph=True, backend="inductor")
    # No on-disk compile caches: a cached graph from an older build of the ops (another schema)
    # would be replayed instead of tracing the ops as they are now.
    with torch._inductor.config.patch(fx_graph_cache=False), torch._functorch.config.patch(enable_autograd_cache=False):
        traced_results = run(compiled)
    for eager, traced in zip(run(objective), traced_results):
        torch.testing.assert_close(traced, eager, rtol=1e-10, atol=1e-12)
