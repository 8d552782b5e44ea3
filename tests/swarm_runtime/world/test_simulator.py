"""World: frame timing, determinism, stream independence, ground-truth consistency,
and the shipped scenarios as smoke tests."""

from __future__ import annotations

import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

from swarm_runtime.scenario import Scenario, load_scenario
from swarm_runtime.wire import encode
from swarm_runtime.world import World, WorldFrame
from swarm_runtime.world.feed import world_feed

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"
SHIPPED = ["demo", "los-5", "nlos-5", "forest-8", "forest-16", "swarm-16", "swarm-pass-16"]


def _scenario(**extra: object) -> Scenario:
    base: dict[str, object] = {
        "seed": 3,
        "duration_s": 3.0,
        "formation": {"drones": 4},
        "world": {"forest": {"count": 80, "clearance_m": 0.5}},
    }
    return Scenario.model_validate({**base, **extra})


def _assert_same(a: WorldFrame, b: WorldFrame) -> None:
    assert (a.frame, a.time_s) == (b.frame, b.time_s)
    np.testing.assert_array_equal(a.poses_w, b.poses_w)
    np.testing.assert_array_equal(a.visible, b.visible)
    for sa, sb in zip(a.sensors, b.sensors, strict=True):
        for field in ("dT", "ranges_m", "bearings", "labels"):
            np.testing.assert_array_equal(getattr(sa, field), getattr(sb, field))


def test_frames_have_k_dt_times_and_well_formed_sensors() -> None:
    sc = _scenario()
    world = World(sc)
    frames = list(world.frames())
    assert world.n_frames == sc.n_frames == len(frames) == 30
    assert world.n_drones == 4 and world.dt_s == pytest.approx(0.1)
    assert world.obstacles.shape == (80, 4) and not world.obstacles.flags.writeable
    for k, f in enumerate(frames):
        assert f.frame == k and f.time_s == k * sc.dt_s
        assert f.poses_w.shape == (4, 4, 4) and f.visible.shape == (4, 4)
        assert [s.drone for s in f.sensors] == [0, 1, 2, 3]
        for s in f.sensors:
            assert s.dT.shape == (4, 4) and s.ranges_m.shape == (4,)
            assert s.bearings.shape == (len(s.labels), 3)
            assert np.isnan(s.ranges_m[s.drone])


def test_two_worlds_and_two_iterations_are_bit_identical() -> None:
    sc = _scenario()
    a, b = World(sc), World(sc)
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    for fa, fb, fc in zip(a.frames(), b.frames(), a.frames(), strict=True):
        _assert_same(fa, fb)
        _assert_same(fa, fc)


def test_changing_one_sensor_does_not_shift_the_others() -> None:
    a = World(_scenario())
    b = World(_scenario(sensors={"camera": {"fake_prob": 0.5}, "uwb": {"noise_m": 0.3}}))
    c = World(_scenario(sensors={"pvo": {"trans_noise_m": 0.5}}))
    np.testing.assert_array_equal(a.obstacles, b.obstacles)
    for fa, fb, fc in zip(a.frames(), b.frames(), c.frames(), strict=True):
        for sa, sb, sc in zip(fa.sensors, fb.sensors, fc.sensors, strict=True):
            np.testing.assert_array_equal(sa.dT, sb.dT)
            np.testing.assert_array_equal(sa.ranges_m, sc.ranges_m)
            np.testing.assert_array_equal(sa.bearings, sc.bearings)
            np.testing.assert_array_equal(sa.labels, sc.labels)
            if fa.frame > 0:
                assert not np.array_equal(sa.dT, sc.dT)


def test_noise_free_pvo_composes_to_the_true_poses() -> None:
    sc = _scenario(sensors={"pvo": {"trans_noise_m": 0.0, "rot_noise_deg": 0.0}})
    frames = list(World(sc).frames())
    np.testing.assert_array_equal(frames[0].sensors[0].dT, np.eye(4))
    for prev, cur in zip(frames, frames[1:], strict=False):
        dT = np.stack([s.dT for s in cur.sensors])
        np.testing.assert_allclose(prev.poses_w @ dT, cur.poses_w, atol=1e-9)


def test_labels_are_visible_drones() -> None:
    for f in World(_scenario()).frames():
        for s in f.sensors:
            real = s.labels[s.labels >= 0]
            assert f.visible[s.drone, real].all()


def test_single_drone_world() -> None:
    sc = Scenario.model_validate({"formation": {"drones": 1}, "duration_s": 1.0})
    for f in World(sc).frames():
        (s,) = f.sensors
        assert np.isnan(s.ranges_m).all() and (s.labels == -1).all()


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_run(name: str) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    assert sc.name == name
    start = time.perf_counter()
    frames = list(World(sc).frames())
    elapsed = time.perf_counter() - start
    assert len(frames) == sc.n_frames
    assert elapsed < 5.0  # forest-16 takes ~0.2 s; generous for slow CI machines
    fake = [bool((s.labels == -1).any()) for f in frames for s in f.sensors]
    if name.startswith("forest"):
        assert np.mean(fake) >= 0.40
    blocked = np.mean([f.blocked.sum() for f in frames if f.blocked is not None])
    assert (blocked == 0) == (name == "los-5")


def test_sensor_fault_windows() -> None:
    from swarm_runtime.scenario import scenario_from_dict

    sc = scenario_from_dict(
        {
            "seed": 3,
            "duration_s": 3.0,
            "formation": {"drones": 5},
            "faults": {
                "camera_blackouts": [{"start_s": 1.0, "end_s": 2.0, "drones": [0, 2]}],
                "fake_bursts": [{"start_s": 0.0, "end_s": 0.9, "fake_prob": 1.0}],
                "uwb_faults": [{"start_s": 2.1, "end_s": 3.0, "dropout": 1.0}],
            },
        }
    )
    frames = list(World(sc).frames())
    for wf in frames[10:21]:
        assert len(wf.sensors[0].bearings) == 0 and len(wf.sensors[2].bearings) == 0
    assert any(len(wf.sensors[1].bearings) for wf in frames[10:21])
    for wf in frames[:9]:  # every empty slot holds a fake
        assert all(len(s.labels) == sc.sensors.camera.slots for s in wf.sensors)
    for wf in frames[22:]:
        assert all(np.isnan(s.ranges_m).all() for s in wf.sensors)


def _radio(**network: object) -> Scenario:
    return _scenario(
        formation={"drones": 9, "layout": "lattice", "spacing_m": 10.0, "spin_rad_s": 0.3},
        network=network,
    )


def test_heard_comes_from_the_true_positions_and_the_radio_range() -> None:
    sc = _radio(radio_range_m=12.0)
    frames = list(World(sc).frames())
    for f in frames:
        assert f.heard is not None
        p = f.poses_w[:, :3, 3]
        d = np.linalg.norm(p[:, None] - p[None, :], axis=-1)
        np.testing.assert_array_equal(f.heard, d <= 12.0)
        for s in f.sensors:
            assert s.heard is not None
            np.testing.assert_array_equal(s.heard, f.heard[s.drone])
    # the 3 x 3 lattice: row and column neighbours (10 m) heard, diagonals (14.1 m) not
    assert frames[0].heard.sum(axis=1).tolist() == [3, 4, 3, 4, 5, 4, 3, 4, 3]
    feed = next(world_feed(sc))
    assert feed.sensors[4].heard_ids.tolist() == [1, 3, 4, 5, 7]  # itself included
    assert feed.sensors[0].heard_ids.tolist() == [0, 1, 3]


def test_no_radio_range_is_no_heard_set_and_the_feed_as_before() -> None:
    a, b = World(_radio()), World(_radio(radio_range_m=1000.0))
    for fa, fb, ff in zip(a.frames(), b.frames(), world_feed(_radio()), strict=True):
        assert fa.heard is None and all(s.heard is None for s in fa.sensors)
        assert fb.heard is not None and fb.heard.all()
        _assert_same(fa, fb)  # the radio's draws shift no sensor's
        for msg in ff.sensors:
            assert msg.heard_ids.size == 0  # left out of the payload: as before the field
            fields = msgpack.unpackb(encode(msg), raw=False)
            assert len(fields) == 9


def test_radio_loss_is_seeded_and_shifts_no_sensor() -> None:
    lossy = _radio(radio_range_m=14.5, radio_loss_at_range=1.0)
    runs = [list(World(lossy).frames()) for _ in range(2)]
    clean = list(World(_radio(radio_range_m=14.5)).frames())
    lost = 0
    for fa, fb, fc in zip(*runs, clean, strict=True):
        assert fa.heard is not None and fb.heard is not None and fc.heard is not None
        np.testing.assert_array_equal(fa.heard, fb.heard)
        assert (fa.heard <= fc.heard).all()  # the loss only removes links in range
        lost += int((fc.heard & ~fa.heard).sum())
        _assert_same(fa, fc)
    assert lost > 0
