"""scripts/test.sh: which pytest runs it makes, as which CPU, and what it refuses.

test.sh runs in a copy of the project's skeleton with a stand-in ``.venv/bin/python``
(conftest.py, ``project``) that logs each pytest run with ``ATEN_CPU_CAPABILITY`` and
``ONEDNN_MAX_CPU_ISA`` instead of running it, on a CPU of ``FAKE_CPU``.
"""

import os
import subprocess
from pathlib import Path

import pytest

ISA_TESTS = "tests/ops tests/networks tests/property -m reference or isa"
SET_BY_THE_SUITE = ("PYTHONPATH", "ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "ASANET_ISA_RERUNS",
                    "TORCHINDUCTOR_CACHE_DIR")


def run_test_script(project: Path, *arguments: str, cpu: str = "avx2", **environment) -> subprocess.CompletedProcess:
    """Runs ``bash scripts/test.sh ARGUMENTS`` as a CPU of kind ``cpu``."""
    log = project / ".venv" / "pytest.log"
    log.unlink(missing_ok=True)
    # What an outer test.sh run, or Inductor in the suite's own process, put in the environment.
    env = {key: value for key, value in os.environ.items() if key not in SET_BY_THE_SUITE}
    env.update(FAKE_CPU=cpu, **environment)
    return subprocess.run(["bash", str(project / "scripts" / "test.sh"), *arguments], capture_output=True,
                          text=True, env=env, timeout=120)


def pytest_runs(project: Path) -> list[str]:
    log = project / ".venv" / "pytest.log"
    return log.read_text().splitlines() if log.exists() else []


def test_the_whole_run_repeats_the_isa_tests_as_each_cpu_below_this_one(project):
    result = run_test_script(project, cpu="avx512")
    assert result.returncode == 0, result.stderr
    runs = pytest_runs(project)
    # The suite knows which reruns follow (tests/ops/test_generic_kernels.py leaves them to these).
    assert runs[0] == "ATEN_CPU_CAPABILITY= ONEDNN_MAX_CPU_ISA= ASANET_ISA_RERUNS=avx2 default pytest -q"
    assert runs[1].endswith("pytest -q --doctest-modules --pyargs asanet")
    assert [run.split(" ASANET")[0] for run in runs[2:]] == [
        "ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2", "ATEN_CPU_CAPABILITY=default ONEDNN_MAX_CPU_ISA=SSE41"]
    assert all(ISA_TESTS in run for run in runs[2:])
    assert "[test] as CPU avx2" in result.stdout and "[test] as CPU default" in result.stdout
    assert "asanet kernels: ssim=AS-ASKED" in result.stdout  # the builds that ran are printed
    caches = (project / ".venv" / "inductor.log").read_text().split()
    assert [cache.rsplit("-as-", 1)[1] for cache in caches] == ["avx2", "default"]  # one Inductor cache per CPU


@pytest.mark.parametrize("cpu, below", [("avx2", ["default"]), ("default", [])])
def test_fewer_reruns_on_smaller_cpus(project, cpu, below):
    result = run_test_script(project, cpu=cpu)
    assert result.returncode == 0, result.stderr
    reruns = pytest_runs(project)[2:]
    assert [run.split()[0].removeprefix("ATEN_CPU_CAPABILITY=") for run in reruns] == below


def test_isa_runs_the_arguments_as_that_cpu(project):
    result = run_test_script(project, "--isa", "default", "tests/ops", "-k", "warp", cpu="avx512")
    assert result.returncode == 0, result.stderr
    assert pytest_runs(project) == [
        "ATEN_CPU_CAPABILITY=default ONEDNN_MAX_CPU_ISA=SSE41 ASANET_ISA_RERUNS= pytest -q tests/ops -k warp"]
    result = run_test_script(project, "--isa", "avx2", cpu="avx512")  # no arguments: the whole run, as an AVX2 CPU
    runs = pytest_runs(project)
    assert result.returncode == 0 and len(runs) == 3, result.stderr
    assert all(run.startswith("ATEN_CPU_CAPABILITY=avx2 ONEDNN_MAX_CPU_ISA=AVX2 ") for run in runs[:2])
    assert runs[2].startswith("ATEN_CPU_CAPABILITY=default ONEDNN_MAX_CPU_ISA=SSE41 ")


def test_plain_arguments_run_pytest_only(project):
    result = run_test_script(project, "tests/ops", "-x")
    assert result.returncode == 0, result.stderr
    assert pytest_runs(project) == [
        "ATEN_CPU_CAPABILITY= ONEDNN_MAX_CPU_ISA= ASANET_ISA_RERUNS= pytest -q tests/ops -x"]


@pytest.mark.parametrize("arguments, cpu, message", [
    (["--isa", "sse"], "avx2", "--isa takes avx512, avx2 or default, not 'sse'"),
    (["--isa"], "avx2", "--isa needs a CPU: avx512, avx2 or default"),
    (["--isa", "avx512"], "avx2", "asked to run as avx512, but this CPU runs torch as avx2 at most"),
])
def test_bad_isa_arguments_are_refused(project, arguments, cpu, message):
    result = run_test_script(project, *arguments, cpu=cpu)
    assert result.returncode == 2 and message in result.stderr
    assert pytest_runs(project) == []


@pytest.mark.parametrize("fails_as, runs", [("native", 1), ("avx2", 3)])
def test_a_failing_run_fails_the_whole_run(project, fails_as, runs):
    result = run_test_script(project, cpu="avx512", FAKE_PYTEST_FAILS_AS=fails_as)
    assert result.returncode != 0
    assert len(pytest_runs(project)) == runs  # nothing after the failing run


def test_a_capability_in_the_environment_counts_as_asked(project):
    """``ATEN_CPU_CAPABILITY=avx2 bash scripts/test.sh`` on an AVX-512 CPU: the suite as AVX2, the rerun as generic."""
    result = run_test_script(project, cpu="avx512", ATEN_CPU_CAPABILITY="avx2")
    assert result.returncode == 0, result.stderr
    runs = pytest_runs(project)
    assert runs[0].startswith("ATEN_CPU_CAPABILITY=avx2 ") and "ASANET_ISA_RERUNS=default " in runs[0]
    assert [run.split()[0] for run in runs[2:]] == ["ATEN_CPU_CAPABILITY=default"]
