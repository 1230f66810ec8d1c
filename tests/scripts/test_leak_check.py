"""scripts/leak_check.py: a short run of the leak check (resident memory flat over 200 forward+backward
calls of every fused operator), and proof that the check notices a leak of one output per call.

The full check (10,000 calls per operator) is ``scripts/leak_check.py`` itself.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "leak_check.py"
#: 32x48 inputs: the smallest output (geometric_error's, 12 KiB) leaked 200 times is 2.3 MiB.
SIZE = (32, 48)
CALLS, WARMUP, BOUND_MIB = 200, 30, 1.5


def in_a_fresh_process(body: str) -> dict:
    """Runs ``body`` (which sets ``result``) in a new interpreter and returns ``result``.

    Resident memory is measured in a process of its own: in the test process, the heap left by
    earlier tests absorbs small leaks without growing, and the check would see nothing.
    """
    import asanet

    program = (
        "import importlib.util, json\n"
        f"spec = importlib.util.spec_from_file_location('leak_check', {str(SCRIPT)!r})\n"
        "leak_check = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(leak_check)\n"
        f"SIZE, CALLS, WARMUP, BOUND_MIB = {SIZE!r}, {CALLS}, {WARMUP}, {BOUND_MIB}\n"
        + textwrap.dedent(body)
        + "\nprint(json.dumps(result))\n"
    )
    environment = dict(os.environ, PYTHONPATH=str(Path(asanet.__file__).resolve().parents[1]))
    completed = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, env=environment,
                               timeout=600)
    assert completed.returncode == 0, completed.stderr
    return json.loads(completed.stdout.strip().splitlines()[-1])


def test_resident_memory_stays_flat_over_many_calls_of_every_operator():
    result = in_a_fresh_process("""
        records = leak_check.run(CALLS, WARMUP, BOUND_MIB, size=SIZE)
        result = {"count": len(records), "failed": [leak_check.format_record(r) for r in records if not r["ok"]]}
    """)
    assert result["count"] == 6
    assert not result["failed"], "\n".join(result["failed"])


def test_the_check_notices_one_leaked_output_per_call():
    result = in_a_fresh_process("""
        import torch
        from asanet import ops

        call = leak_check.operator_calls(*SIZE)["geometric_error"]
        kept = []

        def leaking():
            call()
            kept.append(ops.geometric_error(torch.rand(2, 1, *SIZE), torch.rand(2, 1, *SIZE)))

        record = leak_check.check_operator(leaking, CALLS, WARMUP)
        result = {"growth": record["growth"], "text": leak_check.format_record(
            {**record, "op": "leaking", "ok": True, "bound": BOUND_MIB * 2**20})}
    """)
    assert result["growth"] > BOUND_MIB * 2**20, result["text"]
