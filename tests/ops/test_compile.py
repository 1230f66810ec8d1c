"""torch.compile(fullgraph=True) traces all the fused operators and matches eager mode."""

import functools
import sys
from pathlib import Path

import pytest
import torch
import torch._functorch.config
import torch._inductor.config

from asanet import ops
from op_testing import intrinsics, random_pose

# The benchmarks' photometric path (benchmarks/photometric_path.py): what bench_ops.py times is
# what is checked here to trace.
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from photometric_path import view_synthesis_objective  # noqa: E402


@pytest.mark.parametrize("separate_depth", [False, True], ids=["concatenated", "parts"])
def test_compiled_objective_matches_eager(separate_depth):
    """Both forms of the warp's src: [image, source depth] as one tensor, and as two parts, the
    image without gradient (the training objective's)."""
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
    objective = functools.partial(
        view_synthesis_objective, ops, padding_mode="zeros", ssim_weight=0.01, separate_depth=separate_depth
    )

    # As in training, the parts form's image needs no gradient (its backward then skips it).
    requires_grad = (not separate_depth, True, True, True)

    def run(function):
        leaves = [t.clone().requires_grad_(r) for t, r in zip((source, source_depth, target_depth, src_T_tgt),
                                                              requires_grad)]
        loss = function(leaves[0], leaves[1], target, leaves[2], K, leaves[3])
        return [loss, *torch.autograd.grad(loss, [leaf for leaf in leaves if leaf.requires_grad])]

    compiled = torch.compile(objective, fullgraph=True, backend="inductor")
    # No on-disk compile caches: a cached graph from an older build of the ops (another schema)
    # would be replayed instead of tracing the ops as they are now.
    with torch._inductor.config.patch(fx_graph_cache=False), torch._functorch.config.patch(enable_autograd_cache=False):
        traced_results = run(compiled)
    for eager, traced in zip(run(objective), traced_results):
        torch.testing.assert_close(traced, eager, rtol=1e-10, atol=1e-12)
