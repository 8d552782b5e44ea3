"""Starting from a neighbour's state (agents/rejoin.py)."""

from __future__ import annotations

import numpy as np

from agents.rejoin import start_from
from estimator.local import MAX_VAR_M2, MAX_VAR_RAD2
from swarm_runtime.wire import StateMsg


def _state(ids: list[int]) -> StateMsg:
    k = len(ids)
    t = np.array([[2.0 * (j + 1), 0.0, 0.0] for j in ids])
    return StateMsg(
        frame=7, drone=1, ids=np.array(ids), rotvec=np.zeros((k, 3)), t=t, var=np.full(k, 0.01)
    )


def test_a_full_state_gives_every_drone_and_a_neighbourhood_state_only_its_members() -> None:
    full = start_from(_state([0, 2, 3]), drone=0, n=4)
    assert full is not None
    T, var_t, var_r = full
    np.testing.assert_allclose(T[1, :3, 3], [-2.0, 0.0, 0.0])  # the sender, from its view of 0
    np.testing.assert_allclose(T[3, :3, 3], [6.0, 0.0, 0.0])
    assert np.all(var_t[1:] < 2.0)  # its variances, grown with the distance
    part = start_from(_state([0, 2]), drone=0, n=4)  # drone 1 does not estimate drone 3
    assert part is not None
    _, var_t, var_r = part
    assert var_t[3] == MAX_VAR_M2 and var_r[3] == MAX_VAR_RAD2
    assert var_t[2] < 2.0 and var_t[1] < 2.0
    assert start_from(_state([2, 3]), drone=0, n=4) is None  # no view of us
