"""``swarm replay``: recorded sensor frames fed to fresh agents, offline or over Zenoh.

The recording (``swarm run --record``) holds the resolved scenario and every frame's
sensors and truth. Offline, the frames drive :func:`~swarm_runtime.offline.run_offline`
(the same :class:`~agents.core.AgentCore` path as ``swarm run --offline``). Networked,
:func:`~swarm_runtime.launch.run_swarm` launches the run as ``swarm run`` does, with the
world process replaced by the feeder (:func:`run_feeder`, ``swarm feed``), which
publishes the recorded frames instead of simulating them. Lockstep, same matcher and
same PGO setting: the replay's estimates equal the original run's.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from swarm_runtime import keys
from swarm_runtime.launch import RunResult, run_swarm
from swarm_runtime.messages import ControlMsg, encode
from swarm_runtime.offline import run_offline
from swarm_runtime.recorder import Recorder
from swarm_runtime.recording import FeedFrame, Recording
from swarm_runtime.scenario import Scenario, apply_overrides, dump_scenario, scenario_from_dict
from swarm_runtime.supervision import ParentWatch
from swarm_runtime.transport import Bus, SessionConfig, open_session
from swarm_runtime.world_node import (
    START_SETTLE_S,
    WorldStats,
    _barrier,
    _drain,
    _Liveness,
    _wait_membership,
    membership_schedule,
    wait_for_agents,
)

log = logging.getLogger(__name__)


def replay_scenario(recording: Recording, overrides: list[str]) -> Scenario:
    """The recorded scenario with ``a.b=value`` overrides (``matcher=learned``, ...)."""
    data = recording.scenario.model_dump(mode="json")
    origin = f"{recording.path} (recorded scenario, with {' '.join(overrides) or 'no changes'})"
    return scenario_from_dict(apply_overrides(data, overrides, origin), origin)


def default_replay_dir(scenario: Scenario, root: Path = Path("runs")) -> Path:
    """``runs/<name>-replay-<time>``."""
    return root / f"{scenario.name}-replay-{time.strftime('%Y%m%d-%H%M%S')}"


def replay(
    recording: Recording,
    scenario: Scenario,
    run_dir: Path,
    offline: bool,
    on_progress: Callable[[Recorder, int], None] | None = None,
) -> RunResult:
    """Re-estimate ``recording`` with ``scenario`` (see :func:`replay_scenario`).

    Writes a run directory like ``swarm run``: run_dir/scenario.yaml, estimates.csv, ...
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    scenario_file = run_dir / "scenario.yaml"
    scenario_file.write_text(dump_scenario(scenario), encoding="utf-8")
    if offline:
        t0 = time.perf_counter()

        def on_frame(frame: int, rec: Recorder) -> None:
            if on_progress is not None:
                on_progress(rec, frame + 1)

        pgo = scenario.pgo.enabled
        run_offline(scenario, run_dir, pgo, on_frame=on_frame, feed=recording.frames)
        return RunResult(run_dir, True, len(recording.frames), time.perf_counter() - t0)
    feeder = [sys.executable, "-m", "swarm_runtime.cli", "feed", str(recording.path.resolve())]
    feeder += ["--scenario", str(scenario_file)]
    return run_swarm(scenario, scenario_file, run_dir, on_progress, feeder_argv=feeder)


def run_feeder(
    scenario: Scenario, frames: Iterable[FeedFrame], session: SessionConfig, run_id: str
) -> WorldStats:
    """Publish recorded frames to the agents as the world process does, then ``end``.

    Same protocol as :func:`~swarm_runtime.world_node.run_world`: waits for the agents'
    liveliness and for scheduled membership changes, lockstep barrier on telemetry (or
    the wall clock in realtime mode); only the frames come from ``frames``.
    """
    sc, n = scenario, scenario.n_drones
    stats = WorldStats()
    with open_session(session) as zs:
        bus = Bus(zs)
        try:
            live = _Liveness(n)
            bus.watch_liveliness(keys.alive_all(run_id), live.on_change)
            bus.subscribe(keys.telemetry_all(run_id), "telemetry")
            late = {j.drone for j in sc.faults.late_joins}
            wait_for_agents(live, n - len(late), sc.network.start_timeout_s)
            time.sleep(START_SETTLE_S)
            done: dict[int, set[int]] = {}
            t0 = time.monotonic()
            parent = ParentWatch()
            schedule = membership_schedule(sc)
            for ff in frames:
                k = ff.truth.frame
                for drone, present in schedule.get(k, []):
                    _wait_membership(live, drone, present, sc.network.start_timeout_s)
                if parent.gone():
                    log.warning("feeder: the launcher is gone; stopping")
                    break
                bus.put(keys.truth(run_id), encode(ff.truth), "truth", metered=False)
                for msg in ff.sensors:
                    bus.put(keys.sensors(run_id, msg.drone), encode(msg), keys.TOPIC_SENSORS)
                if sc.mode == "lockstep":
                    if not _barrier(bus, live, done, k, sc.network.lockstep_timeout_s):
                        stats.barrier_timeouts += 1
                else:
                    _drain(bus, done)
                    lag = time.monotonic() - (t0 + (k + 1) * sc.dt_s)
                    if lag < 0:
                        time.sleep(-lag)
                    else:
                        stats.deadline_misses += 1
                stats.frames += 1
            if sc.mode == "realtime":
                time.sleep(1.5)  # quiet before the end, as the world does
            bus.put(keys.control(run_id), encode(ControlMsg("end", stats.frames)), "control")
            time.sleep(0.2)
        finally:
            bus.close()
    return stats
