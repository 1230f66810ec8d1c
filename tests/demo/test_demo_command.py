"""``asanet demo``, shortened: it trains, and the trained networks beat the untrained ones."""

import json
import math

from asanet import cli


def test_a_short_demo_learns_and_reports(tmp_path, capsys):
    out = tmp_path / "demo"
    # 24 frames per sequence, 9 epochs of 6 steps: under two minutes on 2 cores, training and
    # evaluation (held-out AbsRel 0.475 -> 0.441, both cosines 0.998 on an AVX2 Zen 2).
    arguments = ["demo", "--out", str(out), "--frames", "24", "--steps-per-epoch", "6", "--quiet"]
    assert cli.main(arguments) == 0
    printed = capsys.readouterr().out
    assert f"report: {out / 'report.md'}" in printed
    summary = json.loads((out / "metrics.json").read_text())
    before, after = summary["metrics"]["untrained"], summary["metrics"]["asanet"]
    assert after["abs_rel"] < before["abs_rel"]  # training lowers the held-out AbsRel
    assert after["cosine_next"] > 0.5 and after["cosine_prev"] > 0.5  # and points the ego-motion forward
    assert math.isfinite(summary["criteria"]["abs_rel_reduction"])
    assert summary["data"]["held_out"] == "02" and after["snippets"] == 22
    report = (out / "report.md").read_text()
    assert "| AbsRel, median-scaled, all pixels |" in report and "untrained" in report
    pictures = sorted(p.name for p in (out / "pictures").iterdir())
    assert "trajectory.png" in pictures and len(pictures) == 4
    for picture in summary["pictures"]:
        assert f"]({picture})" in report and (out / picture).is_file()

    # run again: refused without --overwrite, and the report is kept
    before_text = (out / "report.md").read_text()
    assert cli.main(arguments) == 1
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "report.md").read_text() == before_text
