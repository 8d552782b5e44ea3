"""swarm import and swarm uwb-errors from the command line: a recording, a table, and bad
input as one line and exit status 2."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_runtime.cli import main
from tests.swarm_runtime.datasets.files import write_miluv, write_tiers


def test_import_then_replay_offline(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = write_miluv(tmp_path / "exp")
    out = tmp_path / "recording.mcap"
    assert main(["import", "miluv", str(src), "--out", str(out)]) == 0
    assert "synthesized: camera detections" in capsys.readouterr().out
    run = tmp_path / "run"
    assert (
        main(
            [
                "replay",
                str(out),
                "--offline",
                "--matcher",
                "simple@0.99",
                "--set",
                "estimator.init=coarse",
                "--out",
                str(run),
            ]
        )
        == 0
    )
    assert (run / "metrics.json").is_file()


def test_uwb_errors_prints_the_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_tiers(tmp_path / "bag")
    assert main(["uwb-errors", "tiers", str(bag), "--json", str(tmp_path / "u.json")]) == 0
    assert "| all |" in capsys.readouterr().out and (tmp_path / "u.json").is_file()


@pytest.mark.parametrize("case", ["missing", "columns", "empty", "gap"])
def test_bad_input_exits_2_with_one_line_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    src = write_miluv(tmp_path / "exp", gap_s=1.0 if case == "gap" else 0.0)
    ranges = src / "ifo003" / "uwb_range.csv"
    if case == "missing":
        ranges.unlink()
    elif case == "columns":
        ranges.write_text(ranges.read_text().replace("gt_range", "truth"))
    elif case == "empty":
        ranges.write_text("")
    args = ["import", "miluv", str(src), "--out", str(tmp_path / "r.mcap")]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert ("mocap.csv" if case == "gap" else "ifo003/uwb_range.csv") in err[0]
    assert main(["uwb-errors", "miluv", str(src)]) == 2


@pytest.mark.parametrize("case", ["missing", "not-a-bag", "empty-db"])
def test_a_bad_tiers_bag_exits_2_with_one_line_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str
) -> None:
    bag = tmp_path / "bag"
    if case != "missing":
        bag.mkdir()
    if case == "empty-db":
        (bag / "metadata.yaml").write_text("")
    assert main(["import", "tiers", str(bag), "--out", str(tmp_path / "r.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {bag}: ")
