"""Asynchronous estimation: late increments amend the propagation, late front ends are
brought forward by odometry, and a delayed lockstep run is reproducible."""

from __future__ import annotations

import numpy as np
import pytest

import agents.shares
from agents.core import AgentCore
from agents.lockstep import LockstepSwarm
from agents.neighbours import NeighbourTable, pvo_to_pose
from estimator.aging import bring_forward
from estimator.frame import Share
from estimator.geometry import pose_from_rotvec
from estimator.propagation import ProcessNoise
from swarm_runtime.scenario import Scenario, load_scenario
from swarm_runtime.wire import PvoMsg
from swarm_runtime.world.feed import world_feed


def _increments(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 6) random increments: small rotations, decimetre steps."""
    return np.concatenate([rng.normal(0, 0.05, (n, 3)), rng.normal(0, 0.2, (n, 3))], axis=1)


def test_a_late_increment_amends_the_chain_to_the_true_one() -> None:
    rng = np.random.default_rng(0)
    real = _increments(rng, 8)
    table = NeighbourTable(2, 0)
    for k in range(8):
        if k not in (3, 5):  # frames 3 and 5 come late
            table.on_pvo(PvoMsg(frame=k, drone=1, pvo=real[k]))
        table.increments(k)
    used = np.eye(4)  # the chain propagation used: held motion for frames 3 and 5
    for k in range(8):
        used = used @ pvo_to_pose(table.table[1].used[k])
    amended = used.copy()
    for k in (5, 3):  # in any order
        a = table.on_pvo(PvoMsg(frame=k, drone=1, pvo=real[k]))
        assert a is not None and a.frame == k and a.drone == 1
        amended = amended @ a.correction
    truth = np.eye(4)
    for k in range(8):
        truth = truth @ pvo_to_pose(real[k])
    assert not np.allclose(used, truth, atol=1e-3)
    assert np.allclose(amended, truth, atol=1e-9)
    assert table.on_pvo(PvoMsg(frame=3, drone=1, pvo=real[3])) is None  # once


def test_an_increment_for_a_frame_not_propagated_yet_is_no_amendment() -> None:
    table = NeighbourTable(2, 0)
    table.increments(0)
    assert table.on_pvo(PvoMsg(frame=1, drone=1, pvo=np.ones(6) * 0.01)) is None
    _, fresh = table.increments(1)
    assert fresh[1]


def test_a_share_brought_forward_is_the_share_of_now_without_noise() -> None:
    """Three drones (observer 0, sender 1, target 2) move; a share of frame k' carried to
    k by their exact increments equals the true t_1_2(k), and weighs less."""
    rng = np.random.default_rng(1)
    world = [pose_from_rotvec(rng.normal(0, 0.5, 3), rng.normal(0, 3, 3)) for _ in range(3)]
    inc = {d: _increments(rng, 3) for d in range(3)}
    then = [w.copy() for w in world]
    now = []
    motion = {}
    for d in range(3):
        D = np.eye(4)
        for x in inc[d]:
            D = D @ pvo_to_pose(x)
        motion[d] = D
        now.append(then[d] @ D)

    def rel(poses: list[np.ndarray], a: int, b: int) -> np.ndarray:
        return np.linalg.inv(poses[a]) @ poses[b]

    share = Share(
        src=1,
        ids=np.array([0, 2]),
        t=np.stack([rel(then, 1, 0)[:3, 3], rel(then, 1, 2)[:3, 3]]),
        var=np.array([0.01, 0.01]),
        observed=np.array([True, True]),
    )
    noise = ProcessNoise(trans_sigma_m=0.1, rot_sigma_rad=0.01)
    out = bring_forward(share, 3, lambda d: motion[d], lambda d: rel(now, 0, d)[:3, :3], noise)
    assert out is not None
    assert np.allclose(out.t[0], rel(now, 1, 0)[:3, 3], atol=1e-9)
    assert np.allclose(out.t[1], rel(now, 1, 2)[:3, 3], atol=1e-9)
    assert np.all(out.var > share.var + 3 * 2 * 0.1**2 - 1e-12)
    assert bring_forward(share, 0, lambda d: None, lambda d: np.eye(3), noise) is share
    assert bring_forward(share, 2, lambda d: None, lambda d: np.eye(3), noise) is None


def _scenario(seconds: float, *overrides: str) -> Scenario:
    return load_scenario("scenarios/demo.yaml", [f"duration_s={seconds}", *overrides])


def _fly(sc: Scenario) -> tuple[float, list[list[object]]]:
    """The in-process lockstep swarm over the scenario: its RPE [m] and every agent's
    telemetry per frame."""
    cores = [AgentCore(sc, i) for i in range(sc.n_drones)]
    swarm = LockstepSwarm(cores, "t")
    sq, n, tel = 0.0, 0, []
    for ff in world_feed(sc):
        frames = swarm.frame(ff.sensors)
        tel.append([f.telemetry for f in frames])
        p = ff.truth.poses_w
        for f in frames:
            i = f.telemetry.drone
            for j in range(sc.n_drones):
                if j == i:
                    continue
                R = pose_from_rotvec(p[i, :3], p[i, 3:])
                truth = (np.linalg.inv(R) @ np.append(p[j, 3:], 1.0))[:3]
                sq += float(np.sum((f.telemetry.t_est[j] - truth) ** 2))
                n += 1
    return float(np.sqrt(sq / n)), tel


def test_lockstep_delivers_at_the_first_frame_after_the_delay_with_its_age() -> None:
    sc = _scenario(2.0, "faults.delay.mean_ms=150")
    _, tel = _fly(sc)
    last = tel[-1][0]
    assert last.delayed > 0 and last.late > 0
    ages = {int(a) for a in last.pvo_age_ms[1:]} | {int(a) for a in last.share_age_ms[1:]}
    assert ages == {200}  # sent at k, 150 ms: delivered at k + 2 (100 ms frames)


def test_a_delayed_jittered_lockstep_run_is_reproducible() -> None:
    sc = _scenario(2.0, "faults.delay.mean_ms=60", "faults.delay.jitter_ms=50")
    rpe_a, a = _fly(sc)
    rpe_b, b = _fly(sc)
    assert rpe_a == rpe_b
    for fa, fb in zip(a, b, strict=True):
        for x, y in zip(fa, fb, strict=True):
            assert np.array_equal(x.t_est, y.t_est) and x.reordered == y.reordered
    assert max(t.reordered for t in a[-1]) > 0  # 60 +- 50 ms: some overtake


def test_late_front_ends_brought_forward_keep_the_estimate(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """With every message a frame late, the shares of the last frame carried forward
    keep the swarm localized; without them (only same-frame shares) it drifts."""
    sc = _scenario(6.0, "faults.delay.mean_ms=40")
    used, _ = _fly(sc)
    monkeypatch.setattr(agents.shares, "MAX_SHARE_AGE", 0)
    dropped, _ = _fly(sc)
    assert used < 0.5 * dropped, (used, dropped)
