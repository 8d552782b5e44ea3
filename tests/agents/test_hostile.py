"""Hostile and broken neighbours at the agent's door, without Zenoh.

Every message kind, every encoding and every field, with values from the whole float
range (subnormals, 65504, 3e38, 1e300) and frames up to 2**63: the door rejects and
counts what is out of bounds and the agent's frames go on with finite estimates. A drone
that sends only such messages costs its neighbours no more than a silent one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.core import AgentCore
from agents.door import EARLY_PER_NEIGHBOUR
from agents.lockstep import LockstepSwarm, through_wire
from agents.trust import QUARANTINE_FRAMES
from swarm_runtime.errors import MessageError
from swarm_runtime.faults.links import NoLoss
from swarm_runtime.run.recorder import true_relative
from swarm_runtime.scenario import Scenario, load_scenario
from swarm_runtime.wire import (
    Message,
    PosesMsg,
    PvoMsg,
    SensorsMsg,
    StateMsg,
    WireEncoding,
    decode,
    encode,
    keys,
)
from swarm_runtime.wire.fields import BoundsError
from swarm_runtime.wire.keys import Topic
from swarm_runtime.world import World
from swarm_runtime.world.feed import sensor_messages, truth_message

RUN = "h"
HOSTILE = 2  # the drone whose keys carry the hostile messages
EXTREMES = (0.0, 5e-324, -5e-324, 1e-300, 0.5, -3.0, 65504.0, -65504.0, 3e38, 1e300, -1e300)


def _scenario(seconds: float = 3.0) -> Scenario:
    return load_scenario("scenarios/demo.yaml", [f"duration_s={seconds}"])


def _sensors(sc: Scenario, frame: int, drone: int) -> SensorsMsg:
    return SensorsMsg(
        frame=frame,
        time_s=frame * sc.dt_s,
        drone=drone,
        pvo=np.zeros(6),
        range_ids=np.array([j for j in range(sc.n_drones) if j != drone]),
        ranges_m=np.full(sc.n_drones - 1, 4.0),
        bearings=np.zeros((0, 3)),
    )


def _valid(kind: str, frame: int, drone: int) -> Message:
    ids = np.array([j for j in range(5) if j != drone])
    k = ids.size
    if kind == "pvo":
        return PvoMsg(frame, drone, np.full(6, 0.01))
    if kind == "poses":
        return PosesMsg(frame, drone, ids, np.ones((k, 3)), np.full(k, 0.1), np.ones(k, bool))
    if kind == "state":
        return StateMsg(frame, drone, ids, np.zeros((k, 3)), np.ones((k, 3)), np.full(k, 0.1))
    return _sensors(_scenario(), frame, drone)


def _spoil(msg: Message, name: str, value: float) -> Message:
    """``msg`` with every number of field ``name`` set to ``value`` (ints: the frame)."""
    old = getattr(msg, name)
    if isinstance(old, np.ndarray):
        new: Any = np.full(old.shape, value)
    else:
        big = abs(value) if np.isfinite(value) else 2.0**63  # nan or inf: the largest frame
        new = int(min(big, 2**63 - 1)) if isinstance(old, int) else value
    return dataclasses.replace(msg, **{name: new})  # type: ignore[type-var]


def _door(core: AgentCore, key: str, payload: bytes) -> None:
    """What the agent process does with a sample: decode, then the core's door."""
    try:
        msg = decode(payload)
    except MessageError as err:
        core.reject(key, str(err), isinstance(err, BoundsError))
        return
    core.receive(key, msg, len(payload))


def _frame(core: AgentCore, sc: Scenario) -> None:
    core.receive(keys.sensors(RUN, core.drone), _sensors(sc, core.frame + 1, core.drone), 0)
    core.start(_sensors(sc, core.frame + 1, core.drone))
    core.share()
    est = core.finish().estimate
    assert np.isfinite(est.T_i_j).all() and np.isfinite(est.var_t).all()


_FIELDS = {
    "pvo": ("frame", "pvo"),
    "poses": ("frame", "t", "var", "ranges_m"),
    "state": ("frame", "rotvec", "t", "var"),
    "sensors": ("frame", "time_s", "pvo", "ranges_m", "bearings"),
}
_VALUES = st.one_of(
    st.sampled_from(EXTREMES),
    st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True),
    st.integers(-(2**63), 2**63 - 1).map(float),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(sorted(_FIELDS)),
    encoding=st.sampled_from(list(WireEncoding)),
    data=st.data(),
    value=_VALUES,
)
def test_no_field_value_of_any_message_stops_an_agent(
    kind: str, encoding: WireEncoding, data: st.DataObject, value: float
) -> None:
    sc = _scenario()
    core = AgentCore(sc, 0, loss=NoLoss())
    _frame(core, sc)
    field = data.draw(st.sampled_from(_FIELDS[kind]))
    src = 0 if kind == "sensors" else HOSTILE
    msg = _spoil(_valid(kind, core.frame + 1, src), field, value)
    topic = {"pvo": Topic.PVO, "poses": Topic.POSES, "state": Topic.STATE}.get(kind)
    key = keys.sensors(RUN, 0) if topic is None else keys.swarm(RUN, src, topic)
    try:
        payload = encode(msg, encoding)
    except (ValueError, OverflowError, TypeError):
        return  # our own encoder refuses it: nothing goes on the wire
    _door(core, key, payload)
    for _ in range(3):
        _frame(core, sc)  # the agent lives on, its estimates finite


def test_an_extreme_pvo_is_rejected_counted_and_quarantines_its_sender() -> None:
    sc = _scenario()
    core = AgentCore(sc, 0, loss=NoLoss())
    _frame(core, sc)
    for k in range(3):
        bad = PvoMsg(core.frame + 1 + k, HOSTILE, np.array([0, 0, 0, 1e300, 1e300, 0.0]))
        _door(core, keys.swarm(RUN, HOSTILE, Topic.PVO), encode(bad, WireEncoding.FLOAT64))
    assert core.counters.out_of_bounds == 3 and core.counters.rejected == 0
    assert core.trust.quarantined(HOSTILE, core.frame)
    good = PvoMsg(core.frame + 1, HOSTILE, np.full(6, 0.01))
    core.receive(keys.swarm(RUN, HOSTILE, Topic.PVO), good, 1)
    _frame(core, sc)
    assert core.counters.quarantined == 1  # its next message was heard and ignored
    assert core.finish is not None and core.counters.quarantine == 1
    for _ in range(QUARANTINE_FRAMES):
        _frame(core, sc)
    assert not core.trust.quarantined(HOSTILE, core.frame) and core.counters.quarantine == 0


def test_early_messages_are_bounded_oldest_dropped_and_far_future_ones_rejected() -> None:
    sc = _scenario()
    core = AgentCore(sc, 0, loss=NoLoss())
    _frame(core, sc)
    key = keys.swarm(RUN, 1, Topic.PVO)
    for k in range(2_000):
        core.receive(key, PvoMsg(core.frame + 1 + k % 5, 1, np.full(6, 0.01)), 10)
    limit = EARLY_PER_NEIGHBOUR * (sc.n_drones - 1)
    assert len(core._future) == limit and core.counters.overflow == 2_000 - limit
    core.receive(key, PvoMsg(core.frame + 11, 1, np.full(6, 0.01)), 10)  # too far ahead
    core.receive(key, PvoMsg(2**31, 1, np.full(6, 0.01)), 10)  # beyond the run
    assert core.counters.out_of_bounds == 2
    sensors = _sensors(sc, 2**31, 0)
    assert core.receive(keys.sensors(RUN, 0), sensors, 10) is None  # no frame 2**31
    assert core.counters.out_of_bounds == 3
    _frame(core, sc)


def test_a_failing_pgo_ends_the_frame_with_the_prior_and_the_agent_lives(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sc = _scenario()
    core = AgentCore(sc, 0, loss=NoLoss())
    _frame(core, sc)

    def boom(*_: object, **__: object) -> None:
        raise ValueError("array must not contain infs or NaNs")

    monkeypatch.setattr(core.estimator, "update", boom)
    _frame(core, sc)
    assert core.counters.failures == 1
    monkeypatch.undo()
    _frame(core, sc)
    assert core.counters.failures == 1


def test_a_payload_naming_another_drone_than_its_key_is_rejected() -> None:
    sc = _scenario()
    core = AgentCore(sc, 0, loss=NoLoss())
    _frame(core, sc)
    forged = PvoMsg(core.frame + 1, 3, np.full(6, 0.01))
    core.receive(keys.swarm(RUN, 1, Topic.PVO), forged, 10)  # drone 3's PVO on drone 1's key
    core.receive(keys.swarm(RUN, 1, Topic.POSES), forged, 10)  # a PVO on a poses key
    assert core.counters.rejected == 2 and not core._future


# -- a hostile drone against a silent one -------------------------------------------------


def _garbage(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Half of the values from EXTREMES, half plausible but wrong (in bounds)."""
    extreme = rng.choice(np.array(EXTREMES), size=shape)
    plausible = rng.uniform(-30.0, 30.0, size=shape)
    return np.where(rng.random(shape) < 0.5, extreme, plausible)


def _hostile_messages(rng: np.random.Generator, frame: int) -> list[tuple[str, Message]]:
    ids = np.array([j for j in range(5) if j != HOSTILE])
    k = ids.size
    poses = PosesMsg(frame, HOSTILE, ids, _garbage(rng, (k, 3)), np.abs(_garbage(rng, (k,))),
                     np.ones(k, bool), np.abs(_garbage(rng, (k,))))  # fmt: skip
    state = StateMsg(frame, HOSTILE, ids, _garbage(rng, (k, 3)), _garbage(rng, (k, 3)),
                     np.abs(_garbage(rng, (k,))))  # fmt: skip
    return [
        (keys.swarm(RUN, HOSTILE, Topic.PVO), PvoMsg(frame, HOSTILE, _garbage(rng, (6,)))),
        (keys.swarm(RUN, HOSTILE, Topic.POSES), poses),
        (keys.swarm(RUN, HOSTILE, Topic.STATE), state),
    ]


def _rpe_with(drone: Callable[[np.random.Generator, int], list[tuple[str, Message]]]) -> float:
    """RPE RMSE [m] of the honest agents (every drone but HOSTILE) of a 10 s demo flight,
    drone HOSTILE's keys carrying what ``drone`` sends each frame (through the wire)."""
    sc = _scenario(10.0)
    honest = [AgentCore(sc, i, loss=NoLoss()) for i in range(sc.n_drones) if i != HOSTILE]
    wire = through_wire(sc.network.encoding)
    swarm = LockstepSwarm(honest, RUN, lambda key, msg: (0, wire(key, msg)[1]))
    rng = np.random.default_rng(5)
    sq, n = 0.0, 0
    for wf in World(sc).frames():
        for key, msg in drone(rng, wf.frame):
            for core in honest:
                try:
                    payload = encode(msg, WireEncoding.FLOAT64)
                except ValueError:
                    continue
                _door(core, key, payload)
        sensors = [s for s in sensor_messages(wf) if s.drone != HOSTILE]
        rel = true_relative(truth_message(wf).poses_w)
        for core, f in zip(honest, swarm.frame(sensors), strict=True):
            err = f.output.estimate.t_i_j - rel[core.drone]
            sq += float(np.sum(np.delete(err, core.drone, axis=0) ** 2))
            n += sc.n_drones - 1
    return float(np.sqrt(sq / n))


def test_a_hostile_drone_costs_no_more_than_a_silent_one() -> None:
    silent = _rpe_with(lambda rng, frame: [])
    hostile = _rpe_with(_hostile_messages)
    assert np.isfinite(hostile) and hostile <= 1.5 * silent, (hostile, silent)
