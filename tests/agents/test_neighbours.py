"""A neighbour table's chains of increments: every drone's at once, as the product of its
increments, unknown where one is missing, made again when an increment changes."""

from __future__ import annotations

import numpy as np

from agents.neighbours import CHAIN_DEPTH, NeighbourTable, pvo_to_pose
from swarm_runtime.wire import PvoMsg


def _product(incs: list[np.ndarray]) -> np.ndarray:
    T = np.eye(4)
    for P in pvo_to_pose(np.array(incs).reshape(-1, 6)):
        T = T @ P
    return T


def test_chains_are_the_products_of_the_increments_and_unknown_where_one_is_missing() -> None:
    rng = np.random.default_rng(3)
    n, me, frames = 4, 1, 14
    table = NeighbourTable(n, me)
    inc = rng.normal(scale=[0.02, 0.02, 0.02, 0.3, 0.3, 0.1], size=(n, frames, 6))
    for k in range(frames):
        table.on_own(k, inc[me, k])
        for j in (0, 3):  # drone 2 never heard; drone 3 misses frame 9
            if not (j == 3 and k == 9):
                table.on_pvo(PvoMsg(frame=k, drone=j, pvo=inc[j, k]))
    now = frames - 1
    for span in range(1, CHAIN_DEPTH + 4):  # past the depth made at once, too
        since = now - span
        for j in (0, me):
            got = table.chain(j, since, now)
            assert got is not None and not got.flags.writeable
            np.testing.assert_allclose(got, _product(list(inc[j, since + 1 : now + 1])), atol=1e-12)
        assert table.chain(2, since, now) is None
        assert (table.chain(3, since, now) is None) == (since < 9)
    np.testing.assert_array_equal(table.chain(0, now, now), np.eye(4))
    assert table.chain(7, now - 1, now) is None  # not a drone of the table


def test_a_late_increment_makes_the_chains_again() -> None:
    table = NeighbourTable(2, 0)
    step = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    for k in range(3):
        table.on_own(k, step)
    table.on_pvo(PvoMsg(frame=1, drone=1, pvo=step))
    assert table.chain(1, 0, 2) is None  # frame 2 not yet heard
    table.on_pvo(PvoMsg(frame=2, drone=1, pvo=2 * step))
    got = table.chain(1, 0, 2)
    assert got is not None
    np.testing.assert_allclose(got[:3, 3], [3.0, 0.0, 0.0])


def test_one_increments_pose_is_the_batched_one() -> None:
    from agents.neighbours import _pose_of, _rigid_inv
    from estimator.geometry import pose_inv

    rng = np.random.default_rng(5)
    pvo = np.concatenate([rng.normal(scale=0.3, size=(50, 6)), np.full((1, 6), 1e-6)])
    pvo[-2] = 0.0
    for p in pvo:
        np.testing.assert_allclose(_pose_of(p), pvo_to_pose(p), atol=1e-14)
        np.testing.assert_allclose(_rigid_inv(_pose_of(p)), pose_inv(pvo_to_pose(p)), atol=1e-14)
