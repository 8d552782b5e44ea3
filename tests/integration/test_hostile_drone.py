"""One hostile drone over real Zenoh: it sends, on its own keys, only messages with
values from the whole float range (and telemetry claiming to be others). No agent exits,
the run finishes (exit 0), and the honest agents' RPE stays within 1.5 x the same run
with that drone silent."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from swarm_runtime.errors import MessageError
from swarm_runtime.net.transport import Bus, SessionConfig, free_tcp_port, open_session
from swarm_runtime.wire import (
    PosesMsg,
    PvoMsg,
    StateMsg,
    TelemetryMsg,
    WireEncoding,
    decode,
    encode,
    keys,
)
from swarm_runtime.wire.keys import Topic

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]
HOSTILE = 2
EXTREMES = np.array([5e-324, 65504.0, -65504.0, 3e38, 1e6, 1e300, -1e300, 0.5, -3.0])
# drone 2's agent never starts (it "joins" after the flight): the keys are the hostile's
SETS = ["duration_s=8", "network.run_id=hostile", "faults.late_joins=[{drone: 2, at_s: 99}]"]


def _garbage(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    plausible = rng.uniform(-30.0, 30.0, size=shape)
    return np.where(rng.random(shape) < 0.5, rng.choice(EXTREMES, size=shape), plausible)


def _messages(rng: np.random.Generator, frame: int) -> list[tuple[str, object]]:
    ids = np.array([0, 1, 3, 4])
    g = _garbage
    forged = TelemetryMsg(frame, 0, g(rng, (5, 3)), np.abs(g(rng, (5,))), np.zeros(5, int), 1.0)
    return [
        (keys.swarm("hostile", HOSTILE, Topic.PVO), PvoMsg(frame, HOSTILE, g(rng, (6,)))),
        (keys.swarm("hostile", HOSTILE, Topic.POSES),
         PosesMsg(frame, HOSTILE, ids, g(rng, (4, 3)), np.abs(g(rng, (4,))), np.ones(4, bool))),
        (keys.swarm("hostile", HOSTILE, Topic.STATE),
         StateMsg(frame, HOSTILE, ids, g(rng, (4, 3)), g(rng, (4, 3)), np.abs(g(rng, (4,))))),
        (keys.telemetry("hostile", HOSTILE), forged),  # says it is drone 0
    ]  # fmt: skip


def _attack(endpoint: str, stop: threading.Event) -> int:
    """Every frame drone 0 reports, send the hostile messages of the next one."""
    rng, sent, last = np.random.default_rng(9), 0, -1
    with open_session(SessionConfig(mode="client", connect=(endpoint,))) as zs:
        bus = Bus(zs)
        try:
            bus.subscribe(keys.telemetry("hostile", 0), Topic.TELEMETRY)
            while not stop.is_set():
                item = bus.get(0.05)
                try:
                    frame = decode(item.payload).frame if item else last  # type: ignore[union-attr]
                except MessageError:
                    continue
                if frame <= last:
                    continue
                last = frame
                for key, msg in _messages(rng, frame + 1):
                    bus.put(key, encode(msg, WireEncoding.FLOAT64), Topic.PVO)  # type: ignore[arg-type]
                    sent += 1
        finally:
            bus.close()
    return sent


def _run(tmp_path: Path, name: str, hostile: bool) -> tuple[int, dict, int]:
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    sets = [a for s in [*SETS, f"network.router_listen={endpoint}"] for a in ("--set", s)]
    out = tmp_path / name
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm_runtime.cli", "run", "scenarios/demo.yaml", *sets,
         "--out", str(out)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    stop, sent = threading.Event(), [0]
    thread = threading.Thread(target=lambda: sent.__setitem__(0, _attack(endpoint, stop)))
    try:
        if hostile:
            time.sleep(1.0)  # the launcher's router is up
            thread.start()
        code = proc.wait(timeout=240)
    finally:
        stop.set()
        if thread.is_alive():
            thread.join(timeout=10)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return code, json.loads((out / "metrics.json").read_text()), sent[0]


def test_a_hostile_drone_costs_the_swarm_at_most_half_again_of_a_silent_one(
    tmp_path: Path,
) -> None:
    code_s, silent, _ = _run(tmp_path, "silent", hostile=False)
    code_h, hostile, sent = _run(tmp_path, "hostile", hostile=True)
    assert code_s == 0 and code_h == 0 and sent > 100
    assert hostile["finished"] and hostile["frames_finished"] == silent["frames_finished"] == 80
    assert HOSTILE not in {int(d) for d in hostile["rpe_rmse_m_per_drone"]}  # no forged rows
    assert hostile["rpe_rmse_m"] <= 1.5 * silent["rpe_rmse_m"], (hostile["rpe_rmse_m"], silent)
    rel = hostile["reliability"]["per_agent"]
    assert all(rel[str(d)]["out_of_bounds"] > 0 for d in (0, 1, 3, 4))
