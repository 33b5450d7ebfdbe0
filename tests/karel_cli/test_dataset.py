"""`karel dataset` and `karel dataset-stats`, in process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from karel_cli import main
from synth.dataset.layout import PROGRAMS_FILE


def test_dataset_then_stats(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ds"
    args = ["dataset", "--n", "24", "--out", str(out), "--seed", "2", "--chunk-size", "10"]
    assert main([*args, "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "24 programs (20 train / 4 validation)" in printed and "/s)" in printed
    # The rate counts what the three 10-program chunks made, not the 24 the dataset keeps.
    assert "30 programs made" in printed
    assert len((out / PROGRAMS_FILE).read_text().splitlines()) == 24
    # the same command again: nothing to do, the same dataset
    before = (out / PROGRAMS_FILE).read_bytes()
    assert main([*args, "--no-progress"]) == 0
    assert "0 of 3 chunks generated now" in capsys.readouterr().out
    assert (out / PROGRAMS_FILE).read_bytes() == before

    report = tmp_path / "stats.json"
    assert main(["dataset-stats", str(out), "--json", str(report)]) == 0
    table = capsys.readouterr().out
    for word in ("IFELSE", "REPEAT", "paper", "tokens per program", "states per demonstration"):
        assert word in table
    stats = json.loads(report.read_text())
    assert stats["programs"] == 24 and set(stats["contains"]) == {"IFELSE", "IF", "WHILE", "REPEAT"}
    # HPRL's branch-coverage mode (the default) keeps demonstrations with no action too.
    assert stats["tokens"]["max"] < 40 and stats["demo_states"]["min"] >= 1
    assert stats["generator"]["rejections"]


def test_errors_exit_with_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ds"
    first = ["dataset", "--n", "5", "--out", str(out), "--chunk-size", "5", "--no-progress"]
    assert main(first) == 0
    capsys.readouterr()
    changed = ["dataset", "--n", "5", "--out", str(out), "--chunk-size", "6", "--no-progress"]
    assert main(changed) == 2
    assert "other settings (chunk_size differ)" in capsys.readouterr().err
    assert main(["dataset-stats", str(tmp_path / "nothing-here")]) == 2
    assert "not a directory" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["dataset", "--n", "5", "--out", str(out), "--workers", "0"])


def test_a_dataset_is_extended_never_shrunk(tmp_path: Path, capsys) -> None:
    out = tmp_path / "data"
    common = ["--out", str(out), "--chunk-size", "20", "--no-progress"]
    assert main(["dataset", "--n", "60", *common]) == 0
    programs = (out / PROGRAMS_FILE).read_text()
    chunks = sorted(p.name for p in out.glob("*.hdf5"))
    capsys.readouterr()
    assert main(["dataset", "--n", "30", *common]) == 2
    err = capsys.readouterr().err
    assert "60 programs" in err and "never shrunk" in err and "--n 60" in err
    assert (out / PROGRAMS_FILE).read_text() == programs  # nothing deleted or cut
    assert sorted(p.name for p in out.glob("*.hdf5")) == chunks
    assert main(["dataset", "--n", "80", *common]) == 0  # extending keeps the first 60
    assert (out / PROGRAMS_FILE).read_text().startswith(programs)
