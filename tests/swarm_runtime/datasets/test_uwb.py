"""The real ranges' error statistics beside the simulator's model."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm_runtime.datasets import DatasetFormat, read_flight
from swarm_runtime.datasets.uwb import csv_errors, error_stats, flight_errors, report, table
from tests.swarm_runtime.datasets.files import write_miluv, write_tiers


def test_error_stats_of_a_gaussian_with_a_tail() -> None:
    rng = np.random.default_rng(0)
    e = np.concatenate([rng.normal(0.1, 0.05, 9000), rng.uniform(0.5, 1.0, 1000)])
    s = error_stats(e)
    assert s is not None and abs(s.median_m - 0.1) < 0.02 and abs(s.robust_sigma_m - 0.05) < 0.02
    assert 0.08 < s.tail_share < 0.12 and s.p99_m > 0.9
    assert error_stats(np.array([np.nan])) is None


def test_a_miluv_flight_counts_each_range_once_and_groups_by_first_path_power(
    tmp_path: Path,
) -> None:
    f = read_flight(DatasetFormat.MILUV, write_miluv(tmp_path / "exp"))
    errors, truth, sight = flight_errors(f)
    assert errors.size * 2 == f.ranges.range_m.size  # both robots log each range
    rep = report(f.name, errors, truth, sight)
    assert abs(rep.overall.median_m) < 0.05 and len(rep.by_sight) == 3
    assert any("simulator" in row for row in table(rep))


def test_a_tiers_flight_measures_against_the_motion_capture(tmp_path: Path) -> None:
    f = read_flight(DatasetFormat.TIERS, write_tiers(tmp_path / "bag"))
    errors, _, _ = flight_errors(f)
    assert abs(np.median(errors) - 0.3) < 0.05  # the files' bias


def test_the_processed_csv_counts_a_repeated_range_once(tmp_path: Path) -> None:
    p = tmp_path / "p.csv"
    p.write_text(
        "timestamp,node1,node2,uwb_range,mocap_range\n1,1,3,4.0,3.7\n2,1,3,4.0,3.8\n"
        "3,1,3,4.2,3.9\n3,1,4,2.0,1.9\n"
    )
    e, d = csv_errors(p)
    assert np.allclose(sorted(e), [0.1, 0.3, 0.3]) and d.size == 3
