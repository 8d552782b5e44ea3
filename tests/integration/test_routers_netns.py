"""Several routers: four hosts as network namespaces on one bridge, each with its own
Zenoh router and a quarter of the agents of an 8-drone lockstep swarm (forest-8, 8 s),
the routers meshed (each connects to every other one). The world and ``swarm record``
run on host 0. The same swarm also flies on the same hosts through one router (host 0's,
every agent connecting to it across the bridge), and the two run directories are
compared: both finish every frame, every process exits 0, each agent's comm figures
(msgs/s and bytes/s, sent and received) are within 15% of the one-router run and its
message counts equal, and the RPE, matches and estimates are identical (lockstep).
During each flight ``ss -tnp`` shows which processes hold connections between hosts:
only the routers, each to all others (four routers); the remote agents (one router).
Needs root (ip netns); skipped with the reason otherwise. Namespaces are always removed
and every process started here is reaped, by PID.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.integration import test_netns as _netns

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.netns, pytest.mark.multiprocess, pytest.mark.slow]
SWARM = [sys.executable, "-m", "swarm_runtime.cli"]
# forest-8 made short; SWARM_ROUTERS_SCENARIO / SWARM_ROUTERS_DURATION run another
SCENARIO_FILE = os.environ.get("SWARM_ROUTERS_SCENARIO", "scenarios/forest-8.yaml")
DURATION_S = os.environ.get("SWARM_ROUTERS_DURATION", "8")
N_HOSTS = 4
PORT = 7447
COMM_KEYS = ("tx_msgs_per_s", "rx_msgs_per_s", "tx_bytes_per_s", "rx_bytes_per_s")
TOLERANCE = 0.15

hosts = _netns.hosts  # the bridge and its four hosts (10.77.0.1-4), removed afterwards


def _endpoint(host: int) -> str:
    return f"tcp/10.77.0.{host + 1}:{PORT}"


def _probe_netns() -> str | None:
    """Why namespaces cannot be made here, or None."""
    reason = _netns._can_netns()
    if reason:
        return reason
    name = f"swprobe{secrets.token_hex(2)}"
    made = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True, timeout=20)
    if made.returncode != 0:
        return f"`ip netns add` fails here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=20)
    return None


@pytest.fixture
def four_hosts(request: pytest.FixtureRequest) -> list[str]:
    reason = _probe_netns()
    if reason:
        pytest.skip(reason)
    names: list[str] = request.getfixturevalue("hosts")
    return names


@dataclass
class Deployment:
    """One flight of the swarm over the namespaces: its run directory (by `swarm
    record`), the world's wall time, every process's exit status."""

    run_dir: Path
    world_wall_s: float
    exit_codes: dict[str, int | None]

    def metrics(self) -> dict[str, Any]:
        data: dict[str, Any] = json.loads((self.run_dir / "metrics.json").read_text())
        return data


def _log_tail(path: Path, n: int = 3000) -> str:
    return path.read_text(errors="replace")[-n:] if path.exists() else "(no log)"


def _wait_for_line(proc: subprocess.Popen[bytes], log: Path, text: str, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if log.exists() and text in log.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    raise AssertionError(f"{log.name}: no {text!r} within {timeout_s} s:\n{_log_tail(log)}")


_SOCKET = re.compile(r"(\S+):(\d+)\s+(\S+):(\d+)\s+users:\(\((.*)\)\)")


def _cross_host_links(hosts: list[str]) -> dict[int, dict[int, list[int]]]:
    """Per host and other host (by the peer address 10.77.0.K): the PID owning each
    established TCP connection between them."""
    links: dict[int, dict[int, list[int]]] = {}
    for h, ns in enumerate(hosts):
        out = subprocess.run(
            ["ip", "netns", "exec", ns, "ss", "-tnpH", "state", "established"],
            capture_output=True, text=True, timeout=10,
        ).stdout  # fmt: skip
        links[h] = {}
        for m in _SOCKET.finditer(out):
            peer = m.group(3)
            if peer.startswith("10.77.0.") and int(peer.rsplit(".", 1)[1]) - 1 != h:
                pids = [int(p) for p in re.findall(r"pid=(\d+)", m.group(5))]
                links[h].setdefault(int(peer.rsplit(".", 1)[1]) - 1, []).extend(pids)
    return links


def _fly(hosts: list[str], scenario: Path, n_drones: int, routers: int, out: Path) -> Deployment:
    """Routers on hosts 0..routers-1 (each connecting to every other one), the recorder
    and the world on host 0, drone d on host d * 4 // n_drones, connected to its own
    host's router if it has one, to host 0's otherwise."""
    out.mkdir()
    run_id = f"rr{routers}"
    procs: dict[str, subprocess.Popen[bytes]] = {}

    def spawn(host: int, argv: list[str], name: str) -> subprocess.Popen[bytes]:
        with (out / f"{name}.log").open("wb") as log:
            p = subprocess.Popen(
                ["ip", "netns", "exec", hosts[host], *argv],
                cwd=ROOT,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        procs[name] = p
        return p

    codes: dict[str, int | None] = {}
    try:
        for r in range(routers):
            mesh = [a for o in range(routers) if o != r for a in ("--connect", _endpoint(o))]
            argv = [*SWARM, "router", "--listen", f"tcp/0.0.0.0:{PORT}", *mesh]
            p = spawn(r, argv, f"router-{r}")
            _wait_for_line(p, out / f"router-{r}.log", "router listening", 20)
        time.sleep(0.5)  # the routers' links up
        net = ["--run-id", run_id]
        recorder = spawn(
            0,
            [*SWARM, "record", str(scenario), "--connect", _endpoint(0), *net,
             "--out", str(out / "run")],
            "recorder",
        )  # fmt: skip
        for d in range(n_drones):
            host = d * N_HOSTS // n_drones
            router = _endpoint(host if host < routers else 0)
            spawn(
                host,
                [sys.executable, "-m", "agents", "--id", str(d), "--scenario", str(scenario),
                 "--connect", router, *net],
                f"agent-{d}",
            )  # fmt: skip
        time.sleep(1.0)  # the recorder subscribed before the first frame
        t0 = time.perf_counter()
        world = spawn(0, [*SWARM, "world", str(scenario), "--connect", _endpoint(0), *net], "world")
        links: dict[int, dict[int, set[int]]] = {h: {} for h in range(N_HOSTS)}
        while world.poll() is None:  # who holds a connection between hosts, during the run
            assert time.perf_counter() - t0 < 240, "the world did not end within 240 s"
            for h, peers in _cross_host_links(hosts).items():
                for o, pids in peers.items():
                    links[h].setdefault(o, set()).update(pids)
            time.sleep(1.0)
        wall = time.perf_counter() - t0
        assert world.returncode == 0, f"{routers} router(s): world:\n{_log_tail(out / 'world.log')}"
        recorder.wait(timeout=60)
        for name, p in procs.items():
            if name.startswith("agent-"):
                p.wait(timeout=30)
        for name, p in procs.items():
            if name.startswith("router-"):
                assert p.poll() is None, f"{name} died:\n{_log_tail(out / f'{name}.log')}"
                p.terminate()  # a router runs until SIGTERM; it then exits 0
                p.wait(timeout=15)
    finally:
        for p in procs.values():  # only what this test started, by PID
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=10)
        codes = {name: p.returncode for name, p in procs.items()}
    for name, code in codes.items():
        assert code == 0, (
            f"{routers} router(s): {name} exited {code}:\n{_log_tail(out / f'{name}.log')}"
        )
    _check_links(links, procs, routers, n_drones)
    return Deployment(out / "run", wall, codes)


def _check_links(
    links: dict[int, dict[int, set[int]]],
    procs: dict[str, subprocess.Popen[bytes]],
    routers: int,
    n_drones: int,
) -> None:
    """Traffic between hosts went where it should: between every pair of routers, and
    only from them (several routers); from the agents of hosts 1-3 to host 0 (one)."""
    named = {p.pid: name for name, p in procs.items()}
    print(f"{routers} router(s): connections between hosts, by process:", {
        h: {o: sorted(named.get(pid, str(pid)) for pid in pids) for o, pids in peers.items()}
        for h, peers in links.items()
    })  # fmt: skip
    for h in range(N_HOSTS):
        if routers > 1:
            others, owners = set(range(N_HOSTS)) - {h}, {procs[f"router-{h}"].pid}
        elif h == 0:
            others, owners = set(range(1, N_HOSTS)), {procs["router-0"].pid}
        else:
            own = [d for d in range(n_drones) if d * N_HOSTS // n_drones == h]
            others, owners = {0}, {procs[f"agent-{d}"].pid for d in own}
        assert set(links[h]) == others, (h, links[h])
        assert set().union(*links[h].values()) == owners, (h, links[h])


def test_four_meshed_routers_fly_the_swarm_with_the_one_router_figures(
    four_hosts: list[str], tmp_path: Path
) -> None:
    from swarm_runtime.scenario import dump_scenario, load_scenario

    sets = [f"duration_s={DURATION_S}", "mode=lockstep", "network.start_timeout_s=30"]
    loaded = load_scenario(ROOT / SCENARIO_FILE, sets)
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(dump_scenario(loaded))
    n, n_frames = loaded.n_drones, loaded.n_frames
    runs = {k: _fly(four_hosts, scenario, n, k, tmp_path / f"routers-{k}") for k in (1, N_HOSTS)}
    m = {k: d.metrics() for k, d in runs.items()}
    for k, d in runs.items():
        run_json = json.loads((d.run_dir / "run.json").read_text())
        assert run_json["finished"], (k, run_json["outcome"])
        assert m[k]["finished"] and m[k]["frames_finished"] == n_frames, (k, m[k]["outcome"])
        assert sorted(m[k]["comm"]["per_agent"], key=int) == [str(i) for i in range(n)]
    one, four = m[1], m[N_HOSTS]
    report = [
        f"{loaded.name}, {n} drones, {n_frames} frames, lockstep: one router vs {N_HOSTS}",
        "| per agent | one router | four routers | four / one |",
        "|---|---|---|---|",
    ]
    worst: list[str] = []
    for key in COMM_KEYS:
        a = [one["comm"]["per_agent"][str(i)][key] for i in range(n)]
        b = [four["comm"]["per_agent"][str(i)][key] for i in range(n)]
        ma, mb = sum(a) / n, sum(b) / n
        report.append(f"| {key} (mean) | {ma:,.1f} | {mb:,.1f} | {mb / ma - 1:+.2%} |")
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if abs(y - x) > TOLERANCE * x:
                worst.append(f"agent {i} {key}: one router {x:.1f}, four {y:.1f}")
    rpe = (one["rpe_rmse_m"], four["rpe_rmse_m"])
    wall = (runs[1].world_wall_s, runs[N_HOSTS].world_wall_s)
    report.append(f"| RPE RMSE [m] | {rpe[0]:.4f} | {rpe[1]:.4f} | |")
    report.append(f"| world wall [s] | {wall[0]:.1f} | {wall[1]:.1f} | {wall[1] / wall[0]:.2f} x |")
    print("\n".join(report))
    out = os.environ.get("SWARM_ROUTERS_REPORT")
    if out:
        with Path(out).open("a", encoding="utf-8") as f:
            f.write("\n".join(report) + "\n")
    assert not worst, "comm off by more than 15%:\n" + "\n".join(worst)
    for key in ("tx_msgs_per_s", "rx_msgs_per_s"):  # lockstep: none lost, none duplicated
        counts = [[r["comm"]["per_agent"][str(i)][key] for i in range(n)] for r in (one, four)]
        assert counts[0] == counts[1], (key, counts)
    # lockstep: the same frames, the same inputs; the routers change nothing estimated
    assert four["rpe_rmse_m"] == one["rpe_rmse_m"] and four["match"] == one["match"]
    # (rows in the order the telemetry arrived: compared as sets of rows)
    est = [sorted((d.run_dir / "estimates.csv").read_text().splitlines()) for d in runs.values()]
    assert len(est[0]) > n_frames and est[0] == est[1], "estimates differ: one router and four"
