"""The asanet command: user errors are one line and status 1; programming errors keep their traceback."""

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
