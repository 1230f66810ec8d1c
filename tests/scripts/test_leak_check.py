"""scripts/leak_check.py: a short run of the leak check (resident memory flat over 200 forward+backward
calls of every fused operator), and proof that the check notices a leak of one output per call.

The full check (10,000 calls per operator) is ``scripts/leak_check.py`` itself.
"""

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "leak_check.py"
#: 32x48 inputs: the smallest output (geometric_error's, 12 KiB) leaked 200 times is 2.3 MiB.
SIZE = (32, 48)
CALLS, WARMUP, BOUND_MIB = 200, 30, 1.5


@pytest.fixture(scope="module")
def leak_check():
    spec = importlib.util.spec_from_file_location("asanet_leak_check_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_resident_memory_stays_flat_over_many_calls_of_every_operator(leak_check):
    records = leak_check.run(CALLS, WARMUP, BOUND_MIB, size=SIZE)
    assert len(records) == 6
    failed = [leak_check.format_record(record) for record in records if not record["ok"]]
    assert not failed, "\n".join(failed)


def test_the_check_notices_one_leaked_output_per_call(leak_check):
    call = leak_check.operator_calls(*SIZE)["geometric_error"]
    import torch

    from asanet import ops

    kept = []

    def leaking():
        call()
        kept.append(ops.geometric_error(torch.rand(2, 1, *SIZE), torch.rand(2, 1, *SIZE)))

    record = leak_check.check_operator(leaking, CALLS, WARMUP)
    assert record["growth"] > BOUND_MIB * 2**20, leak_check.format_record({**record, "op": "leaking", "ok": True,
                                                                           "bound": BOUND_MIB * 2**20})
