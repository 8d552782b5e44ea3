"""Swarms up to 128 drones: the limits, the radio range settings and the swarm-* scenes
(one lattice in forest-16's forest density, only the drone count and the area differ)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from swarm_runtime.scenario import Scenario, ScenarioError, load_scenario, scenario_from_dict
from swarm_runtime.scenario.formation import formation_poses_w, frame_times_s, lattice_offsets
from swarm_runtime.wire.fields import MAX_SWARM_DRONES

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"
SIZES = (16, 32, 64, 128)


def test_128_drones_validate_and_129_do_not() -> None:
    big = {"formation": {"drones": 128, "layout": "lattice"}, "network": {"encoding": "float32"}}
    sc = scenario_from_dict(big)
    assert sc.n_drones == 128 == MAX_SWARM_DRONES
    assert sc.memory_estimate() < 1 << 30
    with pytest.raises(ScenarioError, match="formation.drones"):
        scenario_from_dict({**big, "formation": {"drones": 129}})


def test_the_compact_encoding_is_refused_beyond_64_drones() -> None:
    scenario_from_dict({"formation": {"drones": 64}})
    with pytest.raises(ScenarioError, match="network.encoding compact.*float32"):
        scenario_from_dict({"formation": {"drones": 65}})
    for encoding in ("float32", "float64"):
        scenario_from_dict({"formation": {"drones": 65}, "network": {"encoding": encoding}})


def test_faults_may_name_drones_up_to_127() -> None:
    base = {"formation": {"drones": 128}, "network": {"encoding": "float32"}}
    crash = {"crashes": [{"drone": 127, "at_s": 1.0}]}
    assert scenario_from_dict({**base, "faults": crash}).faults.crashes[0].drone == 127
    with pytest.raises(ScenarioError, match="faults.crashes"):
        scenario_from_dict({**base, "faults": {"crashes": [{"drone": 128, "at_s": 1.0}]}})


def test_radio_range_settings() -> None:
    net = Scenario().network
    assert net.radio_range_m is None and net.radio_loss_at_range == 0.0
    sc = scenario_from_dict({"network": {"radio_range_m": 32, "radio_loss_at_range": 0.2}})
    assert sc.network.radio_range_m == 32.0 and sc.network.radio_loss_at_range == 0.2
    for bad in ({"radio_range_m": 0}, {"radio_range_m": -1}, {"radio_loss_at_range": 1.5}):
        with pytest.raises(ScenarioError, match="network.radio"):
            scenario_from_dict({"network": bad})


def _raw(name: str) -> dict[str, object]:
    raw = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    assert isinstance(raw, dict)
    return raw


def test_the_swarm_scenes_differ_only_in_the_drone_count_and_the_area() -> None:
    def common(raw: dict) -> dict:
        out = {k: v for k, v in raw.items() if k not in ("name", "description")}
        out["world"] = {**raw["world"], "area_m": None, "forest": {**raw["world"]["forest"]}}
        out["world"]["forest"]["count"] = None
        out["formation"] = {**raw["formation"], "drones": None}
        return out

    first = common(_raw("swarm-16"))
    for n in SIZES:
        raw = _raw(f"swarm-{n}")
        assert raw["name"] == f"swarm-{n}" and raw["formation"]["drones"] == n
        assert common(raw) == first


@pytest.mark.parametrize("n", SIZES)
def test_swarm_scene_is_a_lattice_in_forest_16s_forest(n: int) -> None:
    sc, f16 = (
        load_scenario(SCENARIOS / f"swarm-{n}.yaml"),
        load_scenario(SCENARIOS / "forest-16.yaml"),
    )
    assert sc.formation.layout == "lattice" and sc.n_drones == n
    assert (sc.duration_s, sc.rate_hz, sc.matcher) == (f16.duration_s, f16.rate_hz, f16.matcher)
    assert sc.world.forest.radius_m == f16.world.forest.radius_m
    assert sc.world.forest.clearance_m == f16.world.forest.clearance_m

    def density(s: Scenario) -> float:
        return s.world.forest.count / (s.world.area_m[0] * s.world.area_m[1])

    assert density(sc) == pytest.approx(density(f16), rel=0.01)
    assert sc.sensors.uwb.max_range_m == 30.0
    assert sc.network.radio_range_m is not None and 30.0 <= sc.network.radio_range_m <= 35.0
    # the forest surrounds every drone's path
    xy = formation_poses_w(sc, frame_times_s(sc))[..., :2, 3]
    cx = sc.trajectory.start_m[0] + sc.trajectory.length_m / 2.0
    length, width, _ = sc.world.area_m
    assert np.abs(xy[..., 0] - cx).max() < length / 2.0 - 5.0
    assert np.abs(xy[..., 1] - sc.trajectory.start_m[1]).max() < width / 2.0 - 5.0


def _in_range(sc: Scenario, range_m: float) -> np.ndarray:
    """(F, N) drones within range_m of each drone (itself not counted)."""
    pos = formation_poses_w(sc, frame_times_s(sc))[..., :3, 3]
    d = np.linalg.norm(pos[:, None] - pos[:, :, None], axis=-1)
    return np.sum(d <= range_m, axis=-1) - 1


def _interior(n: int) -> np.ndarray:
    """(N,) bool: drones with all 8 lattice neighbours."""
    g = lattice_offsets(n)
    steps = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if (dx, dy) != (0, 0)]
    return np.array(
        [all(np.isclose(g, g[k] + s).all(axis=1).any() for s in steps) for k in range(n)]
    )


@pytest.mark.parametrize("n", SIZES)
def test_interior_drones_have_8_to_15_others_in_uwb_range(n: int) -> None:
    sc = load_scenario(SCENARIOS / f"swarm-{n}.yaml")
    counts = _in_range(sc, sc.sensors.uwb.max_range_m)[:, _interior(n)]
    assert counts.min() >= 8 and counts.max() <= 15
    assert (counts.max(axis=0) < n - 1).all()  # nobody ranges everyone


def test_swarm_pass_pairs_leave_uwb_and_radio_range_and_come_back() -> None:
    sc = load_scenario(SCENARIOS / "swarm-pass-16.yaml")
    assert sc.formation.breathe_m > 0 and sc.network.radio_loss_at_range > 0
    pos = formation_poses_w(sc, frame_times_s(sc))[..., :3, 3]
    d = np.linalg.norm(pos[:, None] - pos[:, :, None], axis=-1)
    assert sc.network.radio_range_m is not None
    for range_m in (sc.sensors.uwb.max_range_m, sc.network.radio_range_m):
        inside = d <= range_m
        left = inside[0] & ~inside.all(axis=0)  # in range at take-off, out for a while
        back = left & inside[-60:].any(axis=0)  # and back before the last 6 s
        assert back.sum() >= 2 * 8  # eight pairs or more, both directions
