"""The asanet command: user errors are one line and status 1; programming errors keep their traceback."""

import argparse

import pytest

from asanet import cli
from asanet.geometry import commands as geometry_commands


def run_eval_odometry_raising(monkeypatch, error):
    def failing_run(args):
        raise error

    monkeypatch.setattr(geometry_commands, "run_files", failing_run)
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


def test_positive_number_and_int():
    assert cli.positive_number("2.5") == 2.5 and cli.positive_int("4") == 4
    for text in ("0", "-1", "nan", "inf", "ten"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected a positive number"):
            cli.positive_number(text)
    for text in ("0", "1.5", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected a positive integer"):
            cli.positive_int(text)


def test_every_subcommand_has_help(capsys):
    parser = cli.build_parser()
    commands = parser._subparsers._group_actions[0].choices
    assert {"demo", "synth", "train", "eval-depth", "eval-odometry", "predict", "odometry", "export", "bench",
            "export-gt-depth"} <= set(commands)
    for name in commands:
        with pytest.raises(SystemExit) as exit_info:
            cli.main([name, "--help"])
        assert exit_info.value.code == 0
        assert f"usage: asanet {name}" in capsys.readouterr().out
