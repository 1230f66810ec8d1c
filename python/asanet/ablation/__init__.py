"""Ablation: the paper's Table 3 as one command, over seeds, on data with moving-object ground truth.

``asanet ablate`` trains every row (a named configuration overlay on one base,
:mod:`~asanet.ablation.rows`) with the same data, budget and seeds, evaluates each run on the
held-out sequences with the library's evaluation (:mod:`~asanet.ablation.measure`), and writes
``ablation.md``, ``ablation.json`` and ``ablation.png`` (:mod:`~asanet.ablation.report`). It
resumes: a finished row and seed is not trained again (:mod:`~asanet.ablation.run`).
docs/training.md, ablation.

Layering: above training and evaluation; only the command line imports it.
"""

from .rows import BUILTIN_ROWS, Budget, Row
from .run import AblationOptions, plan_ablation, run_ablation

__all__ = ["BUILTIN_ROWS", "AblationOptions", "Budget", "Row", "plan_ablation", "run_ablation"]
