"""Every ``asanet`` subcommand given missing, unreadable, empty and wrong-typed inputs: one clear
error line on stderr naming the input, a non-zero exit status, never a traceback, and no file
written or changed (the command runs in a folder whose every file is compared before and after).

Table-driven: a new subcommand gets rows in ``ROWS``, at least one of each kind in ``KINDS``
(``test_every_subcommand_has_a_row_of_every_kind`` names what is missing). Argument strings may
use the ``{name}`` fields of :class:`Inputs`.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import pytest

from asanet import cli

#: The kinds of bad input every subcommand is tried with.
KINDS = ("missing", "unreadable", "empty", "wrong-typed")


@dataclass(frozen=True)
class Row:
    """One bad call: ``asanet <command> <args>`` must exit ``status`` with an error line containing ``names``."""

    command: str
    kind: str
    case: str
    args: tuple
    names: str
    status: int = 1  # 2: refused by argparse (usage lines, then the error line)

    def __str__(self) -> str:
        return f"{self.command}-{self.kind}-{self.case}"


@dataclass(frozen=True)
class Inputs:
    """Files in the command's working folder (all relative to it)."""

    missing: str = "missing.txt"
    folder: str = "a_folder"  # a folder where a file is expected: unreadable as a file
    empty: str = "empty.txt"
    binary: str = "binary.bin"  # bytes that are not UTF-8 text, nor a zip, nor an image
    trajectory: str = "trajectory.txt"  # a valid KITTI trajectory of 4 poses
    short: str = "short.txt"  # a valid KITTI line, one pose only
    yaml: str = "broken.yaml"
    keep: str = "keep.json"  # an existing output that must survive
    data: str = "data"  # a valid dataset (KITTI odometry layout, 3 sequences)
    run: str = "old_run"  # a run folder without a checkpoint: config.yaml and log.jsonl must survive


TRAIN = ("--size", "64x64", "--quiet", "--set", "logging.validate=false")
ABLATE = ("--rows", "mine", "--steps", "9", "--seeds", "1", "--out", "new")
SYNTH = ("--frames", "3", "--sequences", "1", "--size", "16x16", "--workers", "1")

ROWS = [
    # eval-odometry GT EST
    Row("eval-odometry", "missing", "gt", ("{missing}", "{trajectory}"), "{missing}"),
    Row("eval-odometry", "missing", "est", ("{trajectory}", "{missing}", "--json", "{keep}"), "{missing}"),
    Row("eval-odometry", "missing", "no-arguments", (), "GT and EST"),
    Row("eval-odometry", "missing", "checkpoint", ("--checkpoint", "{missing}", "--data", "{data}", "--sequences", "02",
                                                   "--json", "{keep}"), "{missing}"),
    Row("eval-odometry", "wrong-typed", "checkpoint-without-data", ("--checkpoint", "{missing}"), "--data"),
    Row("eval-odometry", "unreadable", "gt-is-a-folder", ("{folder}", "{trajectory}"), "{folder}"),
    Row("eval-odometry", "unreadable", "gt-is-binary", ("{binary}", "{trajectory}", "--json", "{keep}"), "{binary}"),
    Row("eval-odometry", "empty", "gt-file", ("{empty}", "{trajectory}"), "{empty}"),
    Row("eval-odometry", "empty", "gt-path", ("", "{trajectory}"), "gt", status=2),
    Row("eval-odometry", "empty", "json-path", ("{trajectory}", "{trajectory}", "--json", ""), "--json", status=2),
    Row("eval-odometry", "wrong-typed", "too-few-poses", ("{short}", "{short}", "--json", "{keep}"), "3 poses"),
    Row("eval-odometry", "wrong-typed", "step", ("{trajectory}", "{trajectory}", "--step", "ten"), "--step", status=2),
    Row("eval-odometry", "wrong-typed", "lengths", ("{trajectory}", "{trajectory}", "--lengths", "-100"), "lengths"),
    Row("eval-odometry", "wrong-typed", "align", ("{trajectory}", "{trajectory}", "--align", "8dof"), "--align",
        status=2),
    Row("eval-odometry", "wrong-typed", "yaml-as-trajectory", ("{yaml}", "{trajectory}"), "{yaml}"),
    # eval-depth --checkpoint CKPT --data DIR
    Row("eval-depth", "missing", "checkpoint", ("--checkpoint", "{missing}", "--data", "{data}", "--json", "{keep}"),
        "{missing}"),
    Row("eval-depth", "missing", "data-folder", ("--checkpoint", "{missing}", "--data", "{missing}"), "{missing}"),
    Row("eval-depth", "missing", "data-option", ("--checkpoint", "{missing}"), "--data", status=2),
    Row("eval-depth", "unreadable", "checkpoint-is-binary", ("--checkpoint", "{binary}", "--data", "{data}"),
        "{binary}"),
    Row("eval-depth", "unreadable", "checkpoint-is-a-folder", ("--checkpoint", "{folder}", "--data", "{data}"),
        "{folder}"),
    Row("eval-depth", "empty", "data-folder", ("--checkpoint", "{binary}", "--data", "{folder}"), "{folder}"),
    Row("eval-depth", "empty", "checkpoint-file", ("--checkpoint", "{empty}", "--data", "{data}"), "{empty}"),
    Row("eval-depth", "wrong-typed", "trajectory-as-checkpoint", ("--checkpoint", "{trajectory}", "--data", "{data}"),
        "{trajectory}"),
    Row("eval-depth", "wrong-typed", "data-is-a-file", ("--checkpoint", "{binary}", "--data", "{trajectory}"),
        "{trajectory}"),
    # predict --checkpoint CKPT INPUT --out DIR
    Row("predict", "missing", "input", ("--checkpoint", "{missing}", "{missing}", "--out", "new"), "{missing}"),
    Row("predict", "missing", "checkpoint", ("--checkpoint", "{missing}", "{data}/sequences/00/image_2",
                                             "--out", "new"), "{missing}"),
    Row("predict", "unreadable", "input-is-binary", ("--checkpoint", "{missing}", "{binary}", "--out", "new"),
        "{binary}"),
    Row("predict", "unreadable", "checkpoint-is-binary", ("--checkpoint", "{binary}", "{data}/sequences/00/image_2",
                                                          "--out", "new"), "{binary}"),
    Row("predict", "empty", "input-folder", ("--checkpoint", "{missing}", "{folder}", "--out", "new"), "{folder}"),
    Row("predict", "empty", "out-path", ("--checkpoint", "{missing}", "{folder}", "--out", ""), "--out", status=2),
    Row("predict", "wrong-typed", "trajectory-as-input", ("--checkpoint", "{missing}", "{trajectory}", "--out", "new"),
        "{trajectory}"),
    Row("predict", "wrong-typed", "max-frames", ("--checkpoint", "{missing}", "{folder}", "--out", "new",
                                                 "--max-frames", "0"), "--max-frames", status=2),
    # odometry --checkpoint CKPT INPUT --out DIR
    Row("odometry", "missing", "input", ("--checkpoint", "{missing}", "{missing}", "--out", "new"), "{missing}"),
    Row("odometry", "missing", "checkpoint", ("--checkpoint", "{missing}", "{data}/sequences/00/image_2",
                                              "--out", "new", "--fx", "1", "--fy", "1", "--cx", "1", "--cy", "1"),
        "{missing}"),
    Row("odometry", "unreadable", "input-is-binary", ("--checkpoint", "{missing}", "{binary}", "--out", "new"),
        "{binary}"),
    Row("odometry", "unreadable", "intrinsics-is-binary", ("--checkpoint", "{missing}", "{data}/sequences/00/image_2",
                                                           "--out", "new", "--intrinsics", "{binary}"), "{binary}"),
    Row("odometry", "empty", "input-folder", ("--checkpoint", "{missing}", "{folder}", "--out", "new"), "{folder}"),
    Row("odometry", "empty", "intrinsics-file", ("--checkpoint", "{missing}", "{data}/sequences/00/image_2",
                                                 "--out", "new", "--intrinsics", "{empty}"), "{empty}"),
    Row("odometry", "wrong-typed", "fps", ("--checkpoint", "{missing}", "{folder}", "--out", "new", "--fps", "fast"),
        "--fps", status=2),
    Row("odometry", "wrong-typed", "partial-intrinsics", ("--checkpoint", "{missing}", "{data}/sequences/00/image_2",
                                                          "--out", "new", "--fx", "50"), "--fx"),
    # export --checkpoint CKPT --out DIR
    Row("export", "missing", "checkpoint", ("--checkpoint", "{missing}", "--out", "new"), "{missing}"),
    Row("export", "unreadable", "checkpoint-is-binary", ("--checkpoint", "{binary}", "--out", "new"), "{binary}"),
    Row("export", "empty", "checkpoint-file", ("--checkpoint", "{empty}", "--out", "new"), "{empty}"),
    Row("export", "empty", "out-path", ("--checkpoint", "{binary}", "--out", ""), "--out", status=2),
    Row("export", "wrong-typed", "size", ("--checkpoint", "{binary}", "--out", "new", "--size", "50x50"), "--size",
        status=2),
    # demo --out DIR
    Row("demo", "missing", "out-value", ("--out",), "--out", status=2),
    Row("demo", "unreadable", "out-is-a-file", ("--out", "{keep}", "--quiet"), "{keep}"),
    Row("demo", "empty", "out-path", ("--out", ""), "--out", status=2),
    Row("demo", "wrong-typed", "minutes", ("--out", "new", "--minutes", "soon"), "--minutes", status=2),
    Row("demo", "wrong-typed", "frames", ("--out", "new", "--frames", "5"), "--frames"),
    # bench [NAME] [ARGS]
    Row("bench", "missing", "benchmark", ("{missing}",), "{missing}", status=2),
    Row("bench", "unreadable", "benchmarks-is-a-file", ("--benchmarks", "{binary}", "ops"), "{binary}"),
    Row("bench", "empty", "benchmarks-folder", ("--benchmarks", "{folder}", "ops"), "{folder}"),
    Row("bench", "empty", "benchmarks-path", ("--benchmarks", "", "ops"), "--benchmarks", status=2),
    Row("bench", "wrong-typed", "arguments-for-all", ("all", "--repeats", "1"), "'all'"),
    # synth --out DIR
    Row("synth", "missing", "out-option", SYNTH, "--out", status=2),
    Row("synth", "unreadable", "out-is-a-file", ("--out", "{keep}", *SYNTH), "{keep}"),
    Row("synth", "unreadable", "out-below-a-file", ("--out", "{keep}/sub", *SYNTH), "{keep}"),
    Row("synth", "empty", "out-path", ("--out", "", *SYNTH), "--out", status=2),
    Row("synth", "wrong-typed", "frames-word", ("--out", "new", "--frames", "many"), "--frames", status=2),
    Row("synth", "wrong-typed", "frames-zero", ("--out", "new", *SYNTH, "--frames", "0"), "frames"),
    Row("synth", "wrong-typed", "size", ("--out", "new", *SYNTH, "--size", "0x0"), "width"),
    Row("synth", "wrong-typed", "workers", ("--out", "new", *SYNTH, "--workers", "0"), "workers"),
    # export-gt-depth --data-path DIR --split-file FILE --out NPZ
    Row("kitti-split", "missing", "data-folder", ("--data", "{missing}", "--out", "new"), "{missing}"),
    Row("kitti-split", "unreadable", "data-is-a-file", ("--data", "{binary}", "--out", "new"), "{binary}"),
    Row("kitti-split", "empty", "data-folder", ("--data", "{folder}", "--out", "new"), "no KITTI raw drives"),
    Row("kitti-split", "wrong-typed", "val-fraction", ("--data", "{folder}", "--out", "new", "--val-fraction", "half"),
        "--val-fraction", status=2),
    Row("export-gt-depth", "missing", "split-file", ("--data-path", "{folder}", "--split-file", "{missing}",
                                                      "--out", "{keep}", "--overwrite"), "{missing}"),
    Row("export-gt-depth", "missing", "data-path", ("--split-file", "{empty}", "--out", "out.npz"), "--data-path",
        status=2),
    Row("export-gt-depth", "unreadable", "split-is-a-folder", ("--data-path", "{folder}", "--split-file", "{folder}",
                                                               "--out", "out.npz"), "{folder}"),
    Row("export-gt-depth", "unreadable", "split-is-binary", ("--data-path", "{folder}", "--split-file", "{binary}",
                                                             "--out", "out.npz"), "{binary}"),
    Row("export-gt-depth", "empty", "split-file", ("--data-path", "{folder}", "--split-file", "{empty}",
                                                   "--out", "{keep}", "--overwrite"), "{empty}"),
    Row("export-gt-depth", "empty", "out-path", ("--data-path", "{folder}", "--split-file", "{empty}", "--out", ""),
        "--out", status=2),
    Row("export-gt-depth", "wrong-typed", "trajectory-as-split", ("--data-path", "{folder}", "--split-file",
                                                                  "{trajectory}", "--out", "out.npz"), "line 1"),
    # ablate --data DIR --rows ROWS --steps N --seeds K --out DIR
    Row("ablate", "missing", "data-folder", ("--data", "{missing}", *ABLATE), "{missing}"),
    Row("ablate", "missing", "row-file", ("--data", "{data}", *ABLATE, "--row", "mine={missing}"), "{missing}"),
    Row("ablate", "missing", "budget", ("--data", "{data}", "--rows", "full", "--seeds", "1", "--out", "new"),
        "--steps", status=2),
    Row("ablate", "unreadable", "row-file-is-binary", ("--data", "{data}", *ABLATE, "--row", "mine={binary}"),
        "{binary}"),
    Row("ablate", "unreadable", "config-is-broken-yaml", ("--data", "{data}", *ABLATE, "--config", "{yaml}"),
        "{yaml}"),
    Row("ablate", "unreadable", "out-is-a-file", ("--data", "{data}", "--rows", "full", "--steps", "9", "--seeds", "1",
                                                  "--out", "{keep}"), "{keep}"),
    Row("ablate", "empty", "data-folder", ("--data", "{folder}", *ABLATE), "{folder}"),
    Row("ablate", "empty", "row-file", ("--data", "{data}", *ABLATE, "--row", "mine={empty}"), "{empty}"),
    Row("ablate", "empty", "out-path", ("--data", "{data}", "--rows", "full", "--steps", "9", "--seeds", "1",
                                        "--out", ""), "--out", status=2),
    Row("ablate", "wrong-typed", "unknown-row", ("--data", "{data}", "--rows", "fastest", "--steps", "9",
                                                 "--seeds", "1", "--out", "new"), "fastest"),
    Row("ablate", "wrong-typed", "seeds", ("--data", "{data}", "--rows", "full", "--steps", "9", "--seeds", "some",
                                           "--out", "new"), "--seeds", status=2),
    Row("ablate", "wrong-typed", "steps-not-split", ("--data", "{data}", "--rows", "full", "--steps", "10",
                                                     "--seeds", "1", "--out", "new"), "--steps 10"),
    # train --data DIR
    Row("train", "missing", "data-option", ("--quiet",), "--data", status=2),
    Row("train", "missing", "data-folder", ("--data", "{missing}", "--out", "{run}", *TRAIN), "{missing}"),
    Row("train", "missing", "config-file", ("--data", "{data}", "--config", "{missing}", *TRAIN), "{missing}"),
    Row("train", "missing", "resume-file", ("--data", "{data}", "--out", "{run}", "--resume", "{missing}", *TRAIN),
        "{missing}"),
    Row("train", "unreadable", "data-is-a-file", ("--data", "{trajectory}", *TRAIN), "{trajectory}"),
    Row("train", "unreadable", "config-is-binary", ("--data", "{data}", "--config", "{binary}", *TRAIN), "{binary}"),
    Row("train", "unreadable", "config-is-broken-yaml", ("--data", "{data}", "--config", "{yaml}", *TRAIN), "{yaml}"),
    Row("train", "unreadable", "resume-is-binary", ("--data", "{data}", "--out", "{run}", "--resume", "{binary}",
                                                    *TRAIN), "{binary}"),
    Row("train", "unreadable", "pretrained-is-binary", ("--data", "{data}", "--out", "{run}", "--pretrained",
                                                        "{binary}", *TRAIN), "{binary}"),
    Row("train", "empty", "data-folder", ("--data", "{folder}", "--out", "{run}", *TRAIN), "{folder}"),
    Row("train", "empty", "out-path", ("--data", "{data}", "--out", "", *TRAIN), "--out", status=2),
    Row("train", "empty", "data-path", ("--data", "", *TRAIN), "--data", status=2),
    Row("train", "wrong-typed", "learning-rate", ("--data", "{data}", "--set", "optim.learning_rate=fast", *TRAIN),
        "learning_rate"),
    Row("train", "wrong-typed", "size", ("--data", "{data}", "--size", "64"), "--size", status=2),
    Row("train", "wrong-typed", "batch-size", ("--data", "{data}", "--batch-size", "two"), "--batch-size", status=2),
    Row("train", "wrong-typed", "out-is-a-file", ("--data", "{data}", "--out", "{keep}", *TRAIN), "{keep}"),
    Row("train", "wrong-typed", "unknown-sequence", ("--data", "{data}", "--out", "{run}", "--set",
                                                     "data.train_sequences=[99]", *TRAIN), "99"),
]


def fill(text: str, inputs: Inputs) -> str:
    return text.format(**vars(inputs))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    from asanet.data.synthetic import SyntheticConfig, write_synthetic_dataset

    root = tmp_path_factory.mktemp("cli_data")
    write_synthetic_dataset(root, SyntheticConfig(sequences=3, frames=3, width=64, height=64, movers=1, seed=1))
    return root


@pytest.fixture
def workspace(tmp_path, dataset, monkeypatch) -> Inputs:
    inputs = Inputs()
    (tmp_path / inputs.folder).mkdir()
    (tmp_path / inputs.empty).write_text("")
    (tmp_path / inputs.binary).write_bytes(bytes(range(128, 256)) * 4)
    pose = "1 0 0 {x} 0 1 0 {y} 0 0 1 {z}\n"
    (tmp_path / inputs.trajectory).write_text("".join(pose.format(x=i, y=i * i, z=2 * i) for i in range(4)))
    (tmp_path / inputs.short).write_text(pose.format(x=0, y=0, z=0))
    (tmp_path / inputs.yaml).write_text("optim: [learning_rate\n")
    (tmp_path / inputs.keep).write_text('{"keep": true}\n')
    (tmp_path / inputs.data).symlink_to(dataset, target_is_directory=True)
    run = tmp_path / inputs.run
    run.mkdir()
    (run / "config.yaml").write_text("# an earlier run's configuration\n")
    (run / "log.jsonl").write_text('{"event": "step", "step": 1}\n')
    monkeypatch.chdir(tmp_path)
    return inputs


def snapshot(folder: Path) -> dict:
    """Every file under ``folder`` (not following the dataset link) and its bytes."""
    return {
        str(path.relative_to(folder)): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file() and not path.is_symlink() and "data" not in path.relative_to(folder).parts[:1]
    }


def run_command(argv: list) -> int:
    try:
        return cli.main(argv)
    except SystemExit as exit:  # argparse refusals
        return exit.code


@pytest.mark.parametrize("row", ROWS, ids=str)
def test_a_bad_input_gives_one_error_line_and_changes_no_file(row, workspace, capsys):
    folder = Path.cwd()
    before = snapshot(folder)
    argv = [row.command, *(fill(arg, workspace) for arg in row.args)]
    status = run_command(argv)  # an exception other than SystemExit here is a traceback: the test fails
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert status == row.status, err
    assert "Traceback" not in err
    errors = [line for line in lines if f"asanet {row.command}: error: " in line]
    assert len(errors) == 1 and lines[-1] == errors[0], err  # argparse prints its usage lines first
    assert fill(row.names, workspace) in errors[0], errors[0]
    assert snapshot(folder) == before, "a refused command changed or created files"


def subcommands() -> list[str]:
    parser = cli.build_parser()
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sorted(action.choices)


def test_every_subcommand_has_a_row_of_every_kind():
    missing = [f"{command}: {kind}" for command in subcommands() for kind in KINDS
               if not any(row.command == command and row.kind == kind for row in ROWS)]
    assert not missing, f"add rows to ROWS for {missing}"
