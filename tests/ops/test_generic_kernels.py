"""The generic (non-AVX2) and the AVX2 builds of every kernel agree with the references too
(where the CPU runs AVX-512, the kernels built for it run by default and the AVX2 copies only here).

ATEN_CPU_CAPABILITY=default makes csrc/ops/common/cpu_dispatch.h choose the generic copies (and
ATEN_CPU_CAPABILITY=avx2 the AVX2 ones), so the tests marked ``reference`` (the kernels against
the pure-PyTorch references: every operator's sample inputs and the special cases of each) run
again in a subprocess with it set. This is the one way those builds are tested.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

HERE = Path(__file__).resolve().parent


def run_reference_tests_with_capability(capability, selection):
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(HERE), "-m", "reference",
               "-k", selection]
    environment = dict(os.environ, ATEN_CPU_CAPABILITY=capability)
    result = subprocess.run(command, env=environment, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert " passed" in result.stdout and " failed" not in result.stdout


@pytest.mark.reference
def test_the_capability_asked_for_is_the_one_used():
    asked = os.environ.get("ATEN_CPU_CAPABILITY")
    if asked:
        assert torch.backends.cpu.get_cpu_capability() == asked.upper()


def test_generic_kernels_match_the_references():
    run_reference_tests_with_capability("default", "not cuda")


def test_avx2_kernels_match_the_references():
    run_reference_tests_with_capability("avx2", "not cuda")
