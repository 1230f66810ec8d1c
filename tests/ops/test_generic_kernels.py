"""The generic (non-AVX2) builds of the warp, auto-select and photometric-error kernels, and the
AVX2 build of auto-select where the AVX-512 one runs by default, agree with the references too.

ATEN_CPU_CAPABILITY=default makes csrc/ops/common/cpu_dispatch.h choose the generic copies (and
ATEN_CPU_CAPABILITY=avx2 the AVX2 ones), so the reference comparisons of those ops run again in a
subprocess with it set.
"""

import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run_tests_with_capability(capability, test_files, selection):
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
               *(str(HERE / name) for name in test_files), "-k", selection]
    environment = dict(os.environ, ATEN_CPU_CAPABILITY=capability)
    result = subprocess.run(command, env=environment, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert " passed" in result.stdout and " failed" not in result.stdout


def test_generic_kernels_match_the_references():
    run_tests_with_capability(
        "default",
        ["test_inverse_warp.py", "test_auto_select.py", "test_photometric_error.py", "test_geometric_error.py"],
        "matches_reference or gradients or nan or non_finite or huge or channel_slices or one_input",
    )


def test_avx2_auto_select_kernels_match_the_references():
    run_tests_with_capability("avx2", ["test_auto_select.py"], "matches_reference or gradients or nan or sources")
