"""The whole swarm on this machine in realtime mode, for 4, 8, 16 and 32 drones.

    .venv/bin/python benchmarks/swarm.py            # 4, 8, 16, 32 drones, 6 s of flight each
    .venv/bin/python benchmarks/swarm.py --quick    # 4 drones, 3 s (CI)
    .venv/bin/python benchmarks/swarm.py --sizes 32 --duration 3 --set mode=lockstep
        # target 2's lockstep run: x_rt is the share of realtime it made

Each size is one networked ``swarm run`` (router hosted by the launcher, one world and one
agent process per drone, ``mode: realtime``) of the forest of benchmarks/frame.py. The
benchmark joins the run as a Zenoh client, like ``swarm monitor``, and timestamps the
world's truth (one per frame) and every agent's telemetry (one per agent-frame); it adds
one subscriber's copy of those two topics to the router's work. It samples
``/proc/<pid>/stat`` (utime + stime) and ``/proc/<pid>/status`` (VmHWM) of the
launcher's children. Printed per size:

- world fps: frames the world published per second (the scenario rate is 10 Hz, --rate);
- agent fps: frames each agent finished per second, mean and slowest agent;
- miss%: the agents' own count of deadline misses (metrics.json ``reliability``): frames
  cut short because the next frame came, or finished more than one period after their
  sensors arrived, as a share of all agent-frames;
- late%: the same seen from outside: agent-frames whose telemetry reached the benchmark
  more than one period after the world published the frame, or never;
- pgo%: of the agent-frames on which the PGO was due (every frame, or every
  ``pgo.period_frames``-th), those that ran it; the others were finished without it
  because the agent was behind (``network.realtime_skip_pgo``, metrics.json
  ``pgo_skipped``);
- lag p50 / p99: the world's publication of a frame to an agent's telemetry of it [ms];
- CPU per agent before the first frame (start-up: imports, session, waiting) and during
  the flight [s], the flight's as a share of one core, peak RSS per agent (mean / max)
  [MiB]; the flight CPU and peak RSS of the world process and of the launcher (the Zenoh
  router plus the recorder);
- RPE of the run (metrics.json);
- x_rt: the world's frame rate as a share of the scenario rate (1 = realtime). In
  lockstep the world waits for every agent's telemetry of a frame before the next, so
  this is how fast the swarm can go (target 2's lockstep half: at least 0.5).

The first line names the mode: ``realtime``, or ``lockstep`` with ``--set mode=lockstep``.
In lockstep the agents count no deadline misses (miss% is 0), and late% still counts the
agent-frames whose telemetry came more than one period after the world's frame.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from swarm_runtime.errors import LaunchError, MessageError, ScenarioError
from swarm_runtime.net.transport import Bus, SessionConfig, free_tcp_port, open_session
from swarm_runtime.scenario import apply_overrides, scenario_from_dict
from swarm_runtime.wire import TelemetryMsg, TruthMsg, decode, keys
from swarm_runtime.wire.keys import Topic

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
RATE_HZ = 10.0  # the scenario rate (--rate)
CONNECT_TIMEOUT_S = 60.0


def scenario(
    n: int, duration_s: float, run_id: str, endpoint: str, rate_hz: float = RATE_HZ
) -> dict[str, object]:
    """The forest of benchmarks/frame.py in realtime mode, as a raw scenario mapping."""
    return {
        "name": f"bench-swarm-{n}",
        "seed": 11,
        "duration_s": duration_s,
        "rate_hz": rate_hz,
        "mode": "realtime",
        "world": {"area_m": [70, 30, 3], "forest": {"count": 300, "clearance_m": 0.4}},
        "formation": {"drones": n, "radius_m": 3.0 + 0.25 * n, "spin_rad_s": 0.02},
        "sensors": {"camera": {"slots": max(8, n + 4)}},
        "network": {"run_id": run_id, "router_listen": endpoint, "start_timeout_s": 240.0},
    }


@dataclass(frozen=True)
class ProcSample:
    """One process at one instant: CPU time [s] and peak resident set [MiB]."""

    role: str  # "agent-<i>", "world", "view" or "launcher"
    cpu_s: float
    peak_rss_mib: float


def _sample(pid: int, role: str) -> ProcSample | None:
    """Read /proc for ``pid``; None once it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = stat[stat.rindex(")") + 2 :].split()  # fields[0] is field 3 (state)
    cpu = (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime, stime
    hwm = [ln.split()[1] for ln in status.splitlines() if ln.startswith("VmHWM:")]
    return ProcSample(role, cpu, int(hwm[0]) / 1024 if hwm else float("nan"))


def _role(pid: int) -> str | None:
    """ "agent-<i>" or "world" from a child's command line; None for anything else."""
    try:
        args = Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")
    except (FileNotFoundError, ProcessLookupError):
        return None
    if "agents" in args and "--id" in args:
        return f"agent-{args[args.index('--id') + 1]}"
    if "view" in args:  # swarm run --view's viewer (benchmarks/view.py)
        return "view"
    return "world" if "world" in args else None


def _children(parent: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except (FileNotFoundError, ProcessLookupError):
                continue
            if int(stat[stat.rindex(")") + 2 :].split()[1]) == parent:
                out.append(int(d.name))
    return out


def snapshot(launcher: int) -> dict[str, ProcSample]:
    """Every process of the run, by role."""
    out = {}
    for pid, role in [(launcher, "launcher")] + [(p, _role(p)) for p in _children(launcher)]:
        s = _sample(pid, role) if role is not None else None
        if s is not None:
            out[s.role] = s
    return out


@dataclass
class Timeline:
    """Wall-clock arrival times [s, monotonic] seen by the benchmark's subscriber."""

    truth: dict[int, float] = field(default_factory=dict)  # frame -> time
    telemetry: dict[int, dict[int, float]] = field(default_factory=dict)  # agent -> frame -> t

    def on(self, topic: str, payload: bytes, now: float) -> None:
        try:
            msg = decode(payload)
        except MessageError:
            return
        if topic == Topic.TRUTH and isinstance(msg, TruthMsg):
            self.truth.setdefault(msg.frame, now)
        elif isinstance(msg, TelemetryMsg):
            self.telemetry.setdefault(msg.drone, {}).setdefault(msg.frame, now)

    def fps(self, stamps: dict[int, float]) -> float:
        t = sorted(stamps.values())
        return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else float("nan")

    def late_share(self, n: int, period_s: float) -> float:
        """Share of the agent-frames (every frame the world published, for each of the
        ``n`` agents) whose telemetry came more than ``period_s`` after the world's frame,
        or never."""
        late = sum(
            f not in self.telemetry.get(a, {}) or self.telemetry[a][f] - t > period_s
            for f, t in self.truth.items()
            for a in range(n)
        )
        return late / max(n * len(self.truth), 1)

    def lag_ms(self) -> np.ndarray:
        """(agent-frames,) time from the world's frame to the agent's telemetry [ms]."""
        lags = [
            (t - self.truth[f]) * 1e3
            for per in self.telemetry.values()
            for f, t in per.items()
            if f in self.truth
        ]
        return np.array(lags)


@dataclass
class Result:
    n: int
    rate_hz: float
    pgo_period: int
    timeline: Timeline
    start: dict[str, ProcSample]
    end: dict[str, ProcSample]
    flight_s: float
    metrics: dict[str, object]


def _connect(endpoint: str, deadline: float) -> SessionConfig:
    """A client config for the launcher's router, once the router accepts connections."""
    config = SessionConfig(mode="client", connect=(endpoint,))
    while True:
        try:
            with open_session(config):
                return config
        except LaunchError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def run(
    n: int,
    duration_s: float,
    workdir: Path,
    rate_hz: float = RATE_HZ,
    overrides: tuple[str, ...] = (),
    extra: tuple[str, ...] = (),
) -> Result:
    """One realtime ``swarm run`` of ``n`` drones, observed from outside; ``overrides``
    are ``key=value`` scenario settings, as ``swarm run --set`` takes them; ``extra``
    more ``swarm run`` arguments (benchmarks/view.py: ``--view``)."""
    run_id, endpoint = f"bench{n}", f"tcp/127.0.0.1:{free_tcp_port()}"
    scn = workdir / f"swarm-{n}.yaml"
    raw = scenario(n, duration_s, run_id, endpoint, rate_hz)
    try:  # a bad --set stops here, before any process starts
        raw = apply_overrides(raw, list(overrides), "benchmarks/swarm.py")
        period = scenario_from_dict(raw, "benchmarks/swarm.py --set").pgo.period_frames
    except ScenarioError as err:
        raise SystemExit(f"error: {err}") from None
    scn.write_text(yaml.safe_dump(raw), encoding="utf-8")
    run_dir = workdir / f"run-{n}"
    frames = int(round(duration_s * rate_hz))
    argv = [sys.executable, "-m", "swarm_runtime.cli", "run", str(scn), "--out", str(run_dir)]
    argv += list(extra)
    with (workdir / f"launcher-{n}.log").open("wb") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
        try:
            config = _connect(endpoint, time.monotonic() + CONNECT_TIMEOUT_S)
            timeline, start, end, flight = _observe(proc, config, run_id, n, frames)
        finally:
            if proc.poll() is None:
                proc.wait(timeout=120)
    if proc.returncode != 0:
        raise SystemExit(f"swarm run of {n} drones failed (see {workdir}/launcher-{n}.log)")
    metrics = json.loads((run_dir / "metrics.json").read_text())
    return Result(n, rate_hz, period, timeline, start, end, flight, metrics)


def _observe(
    proc: subprocess.Popen[bytes], config: SessionConfig, run_id: str, n: int, frames: int
) -> tuple[Timeline, dict[str, ProcSample], dict[str, ProcSample], float]:
    """Timestamp truth and telemetry until the run ends; CPU snapshots at the first frame
    and once the last frame's telemetry is in (or 3 s after the world's last frame)."""
    tl = Timeline()
    start: dict[str, ProcSample] = {}
    end: dict[str, ProcSample] = {}
    t_start = t_end = 0.0
    with open_session(config) as zs:
        bus = Bus(zs)
        try:
            bus.subscribe(keys.truth(run_id), Topic.TRUTH)
            bus.subscribe(keys.telemetry_all(run_id), Topic.TELEMETRY)
            while proc.poll() is None and not end:
                item = bus.get(0.05)
                now = time.monotonic()
                if item is not None:
                    tl.on(item.topic, item.payload, now)
                if not start and tl.truth:
                    start, t_start = snapshot(proc.pid), now
                last = tl.truth.get(frames - 1)
                done = sum(frames - 1 in per for per in tl.telemetry.values()) == n
                if start and last is not None and (done or now - last > 3.0):
                    end, t_end = snapshot(proc.pid), now
        finally:
            bus.close()
    return tl, start, end, t_end - t_start


def _agents(s: dict[str, ProcSample]) -> list[ProcSample]:
    return [v for k, v in s.items() if k.startswith("agent-")]


def report(r: Result) -> str:
    """One table row of a result."""
    tl, m = r.timeline, r.metrics
    agent_fps = [tl.fps(per) for per in tl.telemetry.values()] or [float("nan")]
    per_agent = m["reliability"]["per_agent"]  # type: ignore[index]
    misses = sum(a["deadline_misses"] for a in per_agent.values())
    agent_frames = sum(a["frames"] for a in per_agent.values())
    skipped = sum(a.get("pgo_skipped", 0) for a in per_agent.values())
    due = agent_frames / r.pgo_period
    lag = tl.lag_ms()
    p50, p99 = np.percentile(lag, [50, 99]) if lag.size else (np.nan, np.nan)
    starts = {k: v.cpu_s for k, v in r.start.items()}
    cpu = np.array([a.cpu_s - starts.get(a.role, 0.0) for a in _agents(r.end)])
    init = np.mean([a.cpu_s for a in _agents(r.start)])
    rss = np.array([a.peak_rss_mib for a in _agents(r.end)])

    def proc(role: str) -> str:
        s = r.end.get(role)
        if s is None:
            return f"{'-':>5} {'-':>5}"
        return f"{s.cpu_s - starts.get(role, 0.0):>5.1f} {s.peak_rss_mib:>5.0f}"

    return (
        f"{r.n:>6} {tl.fps(tl.truth):>5.1f} {np.mean(agent_fps):>5.1f} {min(agent_fps):>5.1f}"
        f" {100 * misses / max(agent_frames, 1):>6.1f}"
        f" {100 * tl.late_share(r.n, 1.0 / r.rate_hz):>6.1f}"
        f" {100 * (1 - skipped / max(due, 1)):>5.0f} {p50:>6.0f} {p99:>6.0f}"
        f" {init:>5.2f} {cpu.mean():>6.2f} {100 * cpu.mean() / r.flight_s:>5.0f}"
        f" {rss.mean():>5.0f} {rss.max():>5.0f} {proc('world')} {proc('launcher')}"
        f" {m['rpe_rmse_m']:>6.3f} {tl.fps(tl.truth) / r.rate_hz:>5.3f}"
    )


HEADER = (
    f"{'drones':>6} {'world':>5} {'agent':>5} {'min':>5} {'miss%':>6} {'late%':>6}"
    f" {'pgo%':>5}"
    f" {'lag50':>6} {'lag99':>6}"
    f" {'init':>5} {'cpu_s':>6} {'cpu%':>5} {'rss':>5} {'rssmx':>5} {'wcpu':>5} {'wrss':>5}"
    f" {'lcpu':>5} {'lrss':>5} {'rpe':>6} {'x_rt':>5}"
)


def mode_of(overrides: list[str]) -> str:
    """The scenario mode the runs will have (``realtime`` unless ``--set mode=...``); a bad
    ``--set`` stops here, before anything is printed or started."""
    raw = scenario(4, 1.0, "mode", "tcp/127.0.0.1:7447")
    try:
        raw = apply_overrides(raw, overrides, "benchmarks/swarm.py")
        return scenario_from_dict(raw, "benchmarks/swarm.py --set").mode
    except ScenarioError as err:
        raise SystemExit(f"error: {err}") from None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="4 drones, 3 s of flight (CI)")
    p.add_argument("--duration", type=float, default=6.0, help="seconds of flight per size")
    p.add_argument("--sizes", type=int, nargs="*", help="drone counts (default 4 8 16 32)")
    p.add_argument("--rate", type=float, default=RATE_HZ, help="scenario rate [Hz]")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a scenario setting for every size, as swarm run --set takes it (repeatable)",
    )
    args = p.parse_args()
    sizes, duration = ((4,), 3.0) if args.quick else ((4, 8, 16, 32), args.duration)
    if args.sizes:
        sizes = tuple(args.sizes)
    mode = mode_of(args.set)
    print(
        f"{mode}, {args.rate:g} Hz, {duration:g} s of flight; fps in frames/s, lag in ms,"
        " RSS in MiB" + "".join(f"; {o}" for o in args.set)
    )
    print(HEADER)
    with tempfile.TemporaryDirectory(prefix="bench-swarm-") as tmp:
        for n in sizes:
            print(report(run(n, duration, Path(tmp), args.rate, tuple(args.set))), flush=True)


if __name__ == "__main__":
    main()
