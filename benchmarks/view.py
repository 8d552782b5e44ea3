"""What the live view costs the agents: realtime runs with and without ``--view``, alternating.

    .venv/bin/python benchmarks/view.py                  # 16 drones, 3 pairs of runs, 8 s each
    .venv/bin/python benchmarks/view.py --quick          # 4 drones, 1 pair, 3 s (CI)
    .venv/bin/python benchmarks/view.py --browser        # + headless Chromium on the page

Each run is benchmarks/swarm.py's (its forest, ``mode: realtime``, the launcher hosting the
router), once as it is and once with ``swarm run --view``: the viewer child subscribes to
truth, sensors and telemetry, and serves the web page. With ``--browser`` a headless
Chromium also shows the page during the ``--view`` runs (on this machine's cores, which
a user's browser elsewhere would not take). The runs alternate (without, with, without,
...) so that drift in the machine's load falls on both alike.

Printed per run: the agents' CPU during the flight [s] (summed over the agents, from
``/proc`` at the first frame and after the last, as benchmarks/swarm.py measures it), the
same as a share of the flight's wall time, the viewer process's own CPU in that time,
the agents' deadline misses and PGO runs (metrics.json ``reliability``: a realtime agent
short of CPU skips PGOs, which lowers its CPU), and the RPE; then the medians without and
with the view, and the view's overhead: median(with) / median(without) - 1.

``--set mode=lockstep`` runs lockstep instead: every agent does all of each frame's work,
so its CPU is the work, whatever the contention.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from swarm import Result, _agents, run  # noqa: E402  (benchmarks/swarm.py, beside this file)

from swarm_runtime.net.transport import free_tcp_port


def agents_cpu_s(r: Result) -> float:
    """The agents' CPU time during the flight [s], summed over the agents."""
    starts = {k: v.cpu_s for k, v in r.start.items()}
    return sum(a.cpu_s - starts.get(a.role, 0.0) for a in _agents(r.end))


def _view_url(log: Path, stop: threading.Event) -> str | None:
    """The page's URL, from the ``live view:`` line swarm run prints (None if stopped)."""
    while not stop.wait(0.2):
        text = log.read_text(errors="replace") if log.exists() else ""
        for line in text.splitlines():
            if line.startswith("live view:"):
                return line.removeprefix("live view:").strip()
    return None


@contextlib.contextmanager
def browser_on(log: Path, enabled: bool) -> Iterator[None]:
    """A headless Chromium on the page swarm run announces in ``log``, if enabled."""
    if not enabled:
        yield
        return
    from swarm_runtime.view.browser import browser

    stop = threading.Event()

    def show() -> None:
        url = _view_url(log, stop)
        if url is None:
            return
        time.sleep(1.0)  # the viewer child starts serving
        with browser() as b:
            b.open(url)
            stop.wait()

    t = threading.Thread(target=show, daemon=True)
    t.start()
    try:
        yield
    finally:
        stop.set()
        t.join(timeout=30.0)


def viewer_cpu_s(r: Result) -> float:
    """The viewer's CPU during the flight [s] (nan without one)."""
    end, start = r.end.get("view"), r.start.get("view")
    return end.cpu_s - (start.cpu_s if start else 0.0) if end else float("nan")


def reliability(r: Result) -> tuple[float, float]:
    """(deadline misses, PGOs run) as shares of the agent-frames [%]."""
    per_agent = r.metrics["reliability"]["per_agent"]  # type: ignore[index]
    frames = max(sum(a["frames"] for a in per_agent.values()), 1)
    misses = sum(a["deadline_misses"] for a in per_agent.values())
    skipped = sum(a.get("pgo_skipped", 0) for a in per_agent.values())
    due = frames / r.pgo_period
    return 100 * misses / frames, 100 * (1 - skipped / max(due, 1))


def one(
    n: int, duration: float, workdir: Path, view: bool, browser: bool, sets: tuple[str, ...]
) -> Result:
    workdir.mkdir(parents=True)
    extra = ("--view", "--view-port", str(free_tcp_port())) if view else ()
    with browser_on(workdir / f"launcher-{n}.log", browser and view):
        return run(n, duration, workdir, overrides=sets, extra=extra)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="4 drones, 1 pair of 3 s runs (CI)")
    p.add_argument("--drones", type=int, default=16)
    p.add_argument("--pairs", type=int, default=3, help="pairs of runs (without, with)")
    p.add_argument("--duration", type=float, default=8.0, help="seconds of flight per run")
    p.add_argument("--browser", action="store_true", help="headless Chromium on the page")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a scenario setting, as swarm run --set (e.g. mode=lockstep)")  # fmt: skip
    args = p.parse_args()
    n, pairs, duration = (4, 1, 3.0) if args.quick else (args.drones, args.pairs, args.duration)
    print(f"{n} drones, {duration:g} s of flight, {pairs} pairs"
          + "".join(f"; {o}" for o in args.set)
          + (", browser on the page" if args.browser else ""))  # fmt: skip
    print(f"{'run':>4} {'view':>5} {'cpu_s':>7} {'cpu%':>6} {'vcpu_s':>7} {'miss%':>6}"
          f" {'pgo%':>5} {'rpe':>6}")  # fmt: skip
    cpu: dict[bool, list[float]] = {False: [], True: []}
    with tempfile.TemporaryDirectory(prefix="bench-view-") as tmp:
        for k in range(2 * pairs):
            view = k % 2 == 1
            r = one(n, duration, Path(tmp) / f"run{k}", view, args.browser, tuple(args.set))
            c = agents_cpu_s(r)
            cpu[view].append(c)
            share = 100 * c / max(r.flight_s, 1e-9)
            miss, pgo = reliability(r)
            print(f"{k:>4} {'yes' if view else 'no':>5} {c:>7.2f} {share:>6.0f}"
                  f" {viewer_cpu_s(r):>7.2f} {miss:>6.1f} {pgo:>5.0f}"
                  f" {r.metrics['rpe_rmse_m']:>6.3f}", flush=True)  # fmt: skip
    without, with_view = statistics.median(cpu[False]), statistics.median(cpu[True])
    print(f"median agents' CPU: without {without:.2f} s, with the view {with_view:.2f} s, "
          f"overhead {100 * (with_view / without - 1):+.1f}%")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
