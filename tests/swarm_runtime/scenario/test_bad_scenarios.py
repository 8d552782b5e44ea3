"""Every malformed scenario in bad_scenarios/ exits 2 with one clear line, no traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from swarm_runtime.cli import main

BAD = sorted((Path(__file__).parent / "bad_scenarios").glob("*.yaml"))
# the field (or the problem) each file's message must name
EXPECT = {
    "unknown-top-key": "sede",
    "unknown-nested-key": "sensors.camera.fov",
    "wrong-type-seed": "seed",
    "wrong-type-drones": "formation.drones",
    "negative-rate": "rate_hz",
    "zero-duration": "duration_s",
    "probability-above-one": "faults.packet_loss",
    "miss-prob-negative": "sensors.camera.miss_prob",
    "fov-too-large": "sensors.camera.fov_deg",
    "bad-mode": "mode",
    "bad-matcher": "matcher",
    "bad-matcher-name": "matcher",
    "too-many-drones": "formation.drones",
    "bad-name": "name",
    "nan-duration": "duration_s",
    "inf-radius": "formation.radius_m",
    "radius-order": "world.forest.radius_m",
    "window-order": "faults.partitions.0",
    "fault-drone-out-of-range": "faults name drones [7]",
    "list-not-mapping": "YAML mapping",
    "scalar-not-mapping": "YAML mapping",
    "bad-yaml": "not valid YAML at line",
    "tab-indent": "not valid YAML at line",
    "bad-topic-loss": "faults.topic_loss",
    "wrong-network-mode": "network.mode",
    "empty": "got empty",
    "not-utf8": "not a UTF-8 text file",
}


def test_there_are_at_least_20_and_each_is_listed() -> None:
    assert len(BAD) >= 20
    assert {p.stem for p in BAD} == set(EXPECT)


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_scenario_exits_2_with_one_line(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert str(path) in err and EXPECT[path.stem] in err, err
    assert "Traceback" not in err


def test_missing_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "r")]) == 2
    assert "no such scenario file" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()  # nothing written for a bad input


def test_no_traceback_from_the_real_console_script() -> None:
    res = subprocess.run(
        [sys.executable, "-m", "swarm_runtime.cli", "run", str(BAD[0])],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert res.returncode == 2 and "Traceback" not in res.stderr
