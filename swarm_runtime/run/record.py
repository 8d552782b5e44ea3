"""Recording a swarm from the network: the run directory of whatever runs on a router.

:class:`RunTap` is what every recorder does with the samples it gets: the launcher's
(``swarm run``) and a stand-alone one joining a deployed swarm (``swarm record``,
:func:`record_swarm`). Truth and telemetry go into the run directory
(:class:`~swarm_runtime.run.recorder.Recorder`), and with ``record`` every sample into
``recording.mcap``. Identity comes from the key: a telemetry payload that names another
drone than its key, or a truth message on any key but the run's truth key, is dropped
and counted.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from swarm_runtime.errors import MessageError
from swarm_runtime.net.transport import Bus, Inbound, SessionConfig, open_session
from swarm_runtime.process import stop_on_signal
from swarm_runtime.run.recorder import Recorder
from swarm_runtime.run.recording import RECORDING_NAME, McapRecorder, recorded_key_exprs
from swarm_runtime.run.result import OnProgress, RunResult, outcome
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import ControlMsg, TelemetryMsg, TruthMsg, decode, keys
from swarm_runtime.wire.keys import Topic

log = logging.getLogger(__name__)

END_DRAIN_S = 0.5  # [s] after the world's end, samples still on their way are taken


@dataclass
class RunTap:
    """A run's recorder on a bus: the run directory, and the recording if any."""

    rec: Recorder
    tap: McapRecorder | None = None
    rejected: int = 0  # samples dropped: malformed, or their key and payload disagree
    ended: bool = False  # the world's ``end`` arrived
    _last: float = field(default_factory=time.monotonic)

    def subscribe(self, bus: Bus, run_id: str) -> None:
        """Subscribe to what the run directory needs (and the recording, with a tap)."""
        bus.subscribe(keys.truth(run_id), Topic.TRUTH)
        bus.subscribe(keys.telemetry_all(run_id), Topic.TELEMETRY)
        bus.subscribe(keys.control(run_id), Topic.CONTROL)
        for key_expr, topic in recorded_key_exprs(run_id) if self.tap is not None else ():
            bus.subscribe(key_expr, topic)

    def drain(self, bus: Bus, timeout_s: float) -> None:
        """Take every sample that arrives within ``timeout_s`` [s] of the first wait."""
        item = bus.get(timeout_s)
        while item is not None:
            self.take(item)
            item = bus.get(0.0)

    def take(self, item: Inbound) -> None:
        """One sample: recorded where its key says it belongs."""
        self._last = time.monotonic()
        try:
            msg = decode(item.payload)
        except MessageError as err:
            self._reject(item, str(err))
            return
        topic = keys.topic_of(item.key)
        if isinstance(msg, TelemetryMsg):
            if topic is not Topic.TELEMETRY or keys.drone_of(item.key) != msg.drone:
                self._reject(item, f"telemetry of drone {msg.drone} on {item.key}")
                return
            self.rec.on_telemetry(msg)
        elif isinstance(msg, TruthMsg):
            if topic is not Topic.TRUTH:
                self._reject(item, f"truth on {item.key}")
                return
            self.rec.on_truth(msg)
        elif isinstance(msg, ControlMsg) and topic is Topic.CONTROL:
            self.ended = self.ended or msg.command == "end"
        if self.tap is not None:
            self.tap.write(item.key, item.payload, msg)

    def idle_s(self) -> float:
        """Seconds since the last sample arrived."""
        return time.monotonic() - self._last

    def _reject(self, item: Inbound, why: str) -> None:
        self.rejected += 1
        log.warning("recorder dropped a %s sample on %s: %s", item.topic, item.key, why)


def record_swarm(
    scenario: Scenario,
    session: SessionConfig,
    run_id: str,
    run_dir: Path,
    record: bool = False,
    on_progress: OnProgress | None = None,
    idle_timeout_s: float | None = None,
) -> RunResult:
    """Record run ``run_id`` of ``scenario`` from the network into ``run_dir`` until the
    world's ``end`` (finished), SIGINT/SIGTERM, or ``idle_timeout_s`` [s] without a
    sample after the first one (default ``network.start_timeout_s``)."""
    idle = scenario.network.start_timeout_s if idle_timeout_s is None else idle_timeout_s
    rec = Recorder(
        run_dir,
        scenario,
        pgo=scenario.pgo.enabled,
        network=f"recorder {', '.join(session.connect)}",
    )
    tap = McapRecorder(run_dir / RECORDING_NAME, scenario, run_id, "recorder") if record else None
    run = RunTap(rec, tap)
    stop = threading.Event()
    previous = {s: signal.signal(s, stop_on_signal(stop)) for s in (signal.SIGINT, signal.SIGTERM)}
    t0, failures = time.perf_counter(), []
    try:
        with open_session(session) as zs:
            bus = Bus(zs)
            try:
                run.subscribe(bus, run_id)
                started = False
                while not run.ended and not stop.is_set():
                    run.drain(bus, 0.1)
                    started = started or bool(rec.frames_done)
                    if on_progress is not None:
                        on_progress(rec, rec.finished_frames())
                    if started and run.idle_s() > idle:
                        failures.append(f"no sample for {idle:.0f} s; the swarm stopped?")
                        break
                if run.ended:
                    run.drain(bus, END_DRAIN_S)
            finally:
                bus.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if stop.is_set():
        failures.append("interrupted")
    return _close(run, time.perf_counter() - t0, failures)


def _close(run: RunTap, wall_s: float, failures: list[str]) -> RunResult:
    rec = run.rec
    done, reason = outcome(rec, rec.scenario.n_frames, failures, run.ended)
    extra: dict[str, object] = {"failures": failures, "rejected_samples": run.rejected}
    if run.tap is not None:
        run.tap.close()
        extra["recording"] = RECORDING_NAME
    interrupted = "interrupted" in failures
    result = RunResult(
        rec.run_dir, done, rec.finished_frames(), wall_s, tuple(failures), reason, interrupted
    )
    rec.close(wall_s, done, extra | result.run_json())
    return result
