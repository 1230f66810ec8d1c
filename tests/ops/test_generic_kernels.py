"""The generic (non-AVX2) builds of the warp, auto-select and photometric-error kernels agree with
the references too.

ATEN_CPU_CAPABILITY=default makes csrc/ops/common/cpu_dispatch.h choose the generic copies, so the
reference comparisons of those ops run again in a subprocess with it set.
"""

import os
import subprocess
import sys
from pathlib import Path


def test_generic_kernels_match_the_references():
    here = Path(__file__).resolve().parent
    command = [
        sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
        str(here / "test_inverse_warp.py"), str(here / "test_auto_select.py"), str(here / "test_photometric_error.py"),
        str(here / "test_geometric_error.py"),
        "-k", "matches_reference or gradients or nan or non_finite or huge or channel_slices or one_input",
    ]
    environment = dict(os.environ, ATEN_CPU_CAPABILITY="default")
    result = subprocess.run(command, env=environment, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert " passed" in result.stdout and " failed" not in result.stdout
