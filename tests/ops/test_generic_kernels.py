"""The generic (non-AVX2) and the AVX2 builds of every kernel agree with the references too
(where the CPU runs AVX-512, the kernels built for it run by default and the AVX2 copies only here).

ATEN_CPU_CAPABILITY=default makes csrc/ops/common/cpu_dispatch.h choose the generic copies (and
ATEN_CPU_CAPABILITY=avx2 the AVX2 ones), so the tests marked ``reference`` (the kernels against
the pure-PyTorch references: every operator's sample inputs and the special cases of each) run
again in a subprocess with it set; among them the check that every kernel table chose the build
asked for (``asanet.ops.kernel_builds()``), so a passing run is a run of those builds. This is the
one way those builds are tested in a plain ``pytest`` run; ``scripts/test.sh`` runs the same tests
as each smaller CPU itself (with oneDNN held to that CPU too) and tells these so
(``ASANET_ISA_RERUNS``), and a run as AVX2 needs no second one.
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from asanet import ops

HERE = Path(__file__).resolve().parent
CMAKE_LISTS = HERE.parents[1] / "CMakeLists.txt"


def tables_built_for_avx512() -> set[str]:
    """The kernel tables CMakeLists.txt also builds for AVX-512 (its ASANET_OPS_AVX512_KERNELS)."""
    match = re.search(r"set\(ASANET_OPS_AVX512_KERNELS ([^)]*)\)", CMAKE_LISTS.read_text())
    assert match, "CMakeLists.txt sets no ASANET_OPS_AVX512_KERNELS"
    return {name.removesuffix("_kernels") for name in match.group(1).split()}


def expected_builds(capability: str) -> dict[str, str]:
    """The build each table runs under ATen's ``capability`` on an x86-64 build (cpu_dispatch.h)."""
    tables = ops.kernel_builds()
    if capability == "DEFAULT":
        return {table: "DEFAULT" for table in tables}
    if capability == "AVX2":
        return {table: "AVX2" for table in tables}
    avx512 = tables_built_for_avx512()
    return {table: "AVX512" if table in avx512 else "AVX2" for table in tables}


def run_reference_tests_with_capability(capability, selection):
    if capability.upper() == torch.backends.cpu.get_cpu_capability():
        pytest.skip(f"the {capability} builds are the ones this run tests")
    if capability in os.environ.get("ASANET_ISA_RERUNS", "").split():
        pytest.skip(f"scripts/test.sh runs the reference tests as a CPU of {capability} itself, after these")
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(HERE), "-m", "reference",
               "-k", selection]
    environment = dict(os.environ, ATEN_CPU_CAPABILITY=capability)
    result = subprocess.run(command, env=environment, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert " passed" in result.stdout and " failed" not in result.stdout


@pytest.mark.reference
def test_the_capability_asked_for_is_the_one_used():
    capability = torch.backends.cpu.get_cpu_capability()
    asked = os.environ.get("ATEN_CPU_CAPABILITY")
    if asked:
        assert capability == asked.upper()
    if capability not in ("DEFAULT", "AVX2", "AVX512"):
        pytest.skip(f"ATen's capability {capability} is not one that asanet builds kernels for")
    if capability != "DEFAULT" and not re.match(r"x86_64|AMD64", os.uname().machine):
        pytest.skip("only x86-64 builds carry the AVX2 and AVX-512 kernels")
    assert ops.kernel_builds() == expected_builds(capability)


def test_every_kernel_table_reports_its_build():
    builds = ops.kernel_builds()
    assert set(builds) == {"auto_select", "geometric_error", "inverse_warp", "motion_field_pose", "ssim"}
    assert set(builds.values()) <= {"DEFAULT", "AVX2", "AVX512"}
    assert tables_built_for_avx512() <= set(builds)


def test_generic_kernels_match_the_references():
    run_reference_tests_with_capability("default", "not cuda")


def test_avx2_kernels_match_the_references():
    run_reference_tests_with_capability("avx2", "not cuda")
