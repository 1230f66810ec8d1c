"""``asanet bench`` finds the checkout's benchmarks and runs one; outside a checkout it says so."""

from pathlib import Path

import pytest

import asanet
from asanet import bench, cli

REPOSITORY = Path(__file__).resolve().parents[1]


def test_finds_the_benchmarks_of_this_checkout():
    assert bench.find_benchmarks(REPOSITORY / "tests") == REPOSITORY / "benchmarks"


def test_outside_a_checkout_names_the_problem(tmp_path, monkeypatch):
    monkeypatch.setattr(asanet, "__file__", str(tmp_path / "site-packages" / "asanet" / "__init__.py"))
    with pytest.raises(FileNotFoundError, match="run `asanet bench` inside a checkout"):
        bench.find_benchmarks(tmp_path)


def test_runs_one_benchmark_with_its_arguments(monkeypatch, capfd):
    monkeypatch.chdir(REPOSITORY)
    assert cli.main(["bench", "data", "--frames", "3", "--repeats", "1"]) == 0
    assert "[bench] data: bench_data.py --frames 3 --repeats 1" in capfd.readouterr().err


def test_all_takes_no_arguments(monkeypatch, capsys):
    monkeypatch.chdir(REPOSITORY)
    assert cli.main(["bench", "all", "--repeats", "1"]) == 1
    assert "name it instead of 'all'" in capsys.readouterr().err
