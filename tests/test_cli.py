"""The asanet command: user errors are one line and status 1; programming errors keep their traceback."""

import argparse

import pytest

from asanet import cli
from asanet.geometry import commands as geometry_commands


def run_eval_odometry_raising(monkeypatch, error):
    def failing_run(args):
        raise error

    monkeypatch.setattr(geometry_commands, "run", failing_run)
    return cli.main(["eval-odometry", "gt.txt", "est.txt"])


@pytest.mark.parametrize("error", [ValueError("bad value"), FileNotFoundError("no such file"), OSError("disk full")])
def test_user_errors_print_one_line_and_return_1(monkeypatch, capsys, error):
    assert run_eval_odometry_raising(monkeypatch, error) == 1
    assert capsys.readouterr().err == f"asanet eval-odometry: error: {error}\n"


@pytest.mark.parametrize("error", [TypeError("unsupported operand"), AttributeError("no attribute"), KeyError("t_err")])
def test_programming_errors_propagate_with_their_traceback(monkeypatch, error):
    with pytest.raises(type(error)):
        run_eval_odometry_raising(monkeypatch, error)


def test_missing_file_is_a_user_error(tmp_path, capsys):
    assert cli.main(["eval-odometry", str(tmp_path / "gt.txt"), str(tmp_path / "est.txt")]) == 1
    assert "gt.txt" in capsys.readouterr().err


def test_parse_size():
    assert cli.parse_size("640x192") == (640, 192)
    assert cli.parse_size("320X96", multiple=32, minimum=64) == (320, 96)
    for text in ("640", "640x", "x192", "640by192", "-640x192", " 640x192", "6.5x2"):
        with pytest.raises(argparse.ArgumentTypeError, match="size must look like WIDTHxHEIGHT"):
            cli.parse_size(text)
    with pytest.raises(argparse.ArgumentTypeError, match="multiples of 32 and at least 64, got '320x90'"):
        cli.parse_size("320x90", multiple=32, minimum=64)
    with pytest.raises(argparse.ArgumentTypeError, match="multiples of 32 and at least 64, got '32x64'"):
        cli.parse_size("32x64", multiple=32, minimum=64)
