"""Several hosts as network namespaces joined by a bridge: router and world on one host,
five agents over three others, realtime over TCP, once per wire encoding (compact and
float32). Asserts that every agent estimated every frame, and compares the bytes our
meter reports per host with the TCP payload bytes the kernel counted for that host's
sockets (``ss -tin``): within 15%, per direction. It also prints the per-message
overheads the kernel's counts imply (the constants of ``swarm_runtime.net.metering``).
Needs root (ip netns); skipped with the reason otherwise. Namespaces are always removed.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from swarm_runtime.net.metering import RX_OVERHEAD_BYTES_PER_MSG, TX_OVERHEAD_BYTES_PER_MSG

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.netns, pytest.mark.multiprocess, pytest.mark.slow]
SCENARIO = """
name: netns
seed: 4
duration_s: 10
mode: realtime
formation: {drones: 5, radius_m: 4.0}
trajectory: {start_m: [-10, 0], length_m: 20}
network: {encoding: %s}
"""
AGENT_HOST = {0: 1, 1: 1, 2: 2, 3: 2, 4: 3}  # drone -> host index (host 0: router, world)
# SWARM_NETNS_SCENARIO=scenarios/forest-8.yaml runs a shipped scenario instead (in realtime,
# drones spread over hosts 1-3): the figures of docs/deployment.md come from that run
SCENARIO_FILE = os.environ.get("SWARM_NETNS_SCENARIO")


def _sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, timeout=20)


def _can_netns() -> str | None:
    if os.geteuid() != 0:
        return "needs root to create network namespaces"
    if shutil.which("ip") is None or shutil.which("ss") is None:
        return "needs the ip and ss tools (iproute2)"
    return None


@pytest.fixture
def hosts() -> Iterator[list[str]]:
    reason = _can_netns()
    if reason:
        pytest.skip(reason)
    tag = secrets.token_hex(2)
    names = [f"sw{tag}h{k}" for k in range(4)]
    bridge_ns = f"sw{tag}br"
    made: list[str] = []
    try:
        _sh("ip", "netns", "add", bridge_ns)
        made.append(bridge_ns)
        _sh("ip", "netns", "exec", bridge_ns, "ip", "link", "add", "br0", "type", "bridge")
        _sh("ip", "netns", "exec", bridge_ns, "ip", "link", "set", "br0", "up")
        for k, ns in enumerate(names):
            _sh("ip", "netns", "add", ns)
            made.append(ns)
            host_if, br_if = f"sw{tag}v{k}", f"sw{tag}b{k}"
            _sh("ip", "link", "add", host_if, "type", "veth", "peer", "name", br_if)
            _sh("ip", "link", "set", host_if, "netns", ns)
            _sh("ip", "link", "set", br_if, "netns", bridge_ns)
            _sh("ip", "netns", "exec", bridge_ns, "ip", "link", "set", br_if, "master", "br0")
            _sh("ip", "netns", "exec", bridge_ns, "ip", "link", "set", br_if, "up")
            _sh(
                "ip",
                "netns",
                "exec",
                ns,
                "ip",
                "addr",
                "add",
                f"10.77.0.{k + 1}/24",
                "dev",
                host_if,
            )
            _sh("ip", "netns", "exec", ns, "ip", "link", "set", host_if, "up")
            _sh("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
        yield names
    finally:
        for ns in reversed(made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20)


_BYTES = re.compile(r"bytes_sent:(\d+).*?bytes_received:(\d+)", re.S)


def _sample_sockets(ns: str) -> dict[str, tuple[int, int]]:
    out = subprocess.run(
        ["ip", "netns", "exec", ns, "ss", "-tinH"], capture_output=True, text=True, timeout=10
    ).stdout
    socks: dict[str, tuple[int, int]] = {}
    blocks = re.split(r"\n(?=\S)", out.strip()) if out.strip() else []
    for block in blocks:
        head = block.split()
        m = _BYTES.search(block.replace("bytes_acked", "x"))
        if len(head) >= 5 and m:
            socks[f"{head[3]}>{head[4]}"] = (int(m.group(1)), int(m.group(2)))
    return socks


def _iface_bytes(ns: str) -> tuple[int, int]:
    text = subprocess.run(
        ["ip", "netns", "exec", ns, "cat", "/proc/net/dev"],
        capture_output=True,
        text=True,
        timeout=10,
    ).stdout
    rx = tx = 0
    for line in text.splitlines()[2:]:
        name, data = line.split(":", 1)
        if name.strip() != "lo":
            f = data.split()
            rx, tx = rx + int(f[0]), tx + int(f[8])
    return tx, rx


@pytest.mark.parametrize("encoding", ["compact", "float32"])
def test_four_hosts_realtime_bytes_match_the_kernel(
    hosts: list[str], tmp_path: Path, encoding: str
) -> None:
    sc = tmp_path / "scenario.yaml"
    agent_host = AGENT_HOST
    if SCENARIO_FILE:
        from swarm_runtime.scenario import dump_scenario, load_scenario

        loaded = load_scenario(
            ROOT / SCENARIO_FILE, ["mode=realtime", f"network.encoding={encoding}"]
        )
        sc.write_text(dump_scenario(loaded))
        agent_host = {d: 1 + d * 3 // loaded.n_drones for d in range(loaded.n_drones)}
        n_frames = loaded.n_frames
    else:
        sc.write_text(SCENARIO % encoding)
        n_frames = 100
    router_ep = "tcp/10.77.0.1:7447"
    py = [sys.executable, "-m"]
    procs: list[subprocess.Popen[bytes]] = []
    peaks: dict[str, dict[str, tuple[int, int]]] = {ns: {} for ns in hosts}
    stop = threading.Event()

    def sampler() -> None:
        while not stop.is_set():
            for ns in hosts[1:]:
                for key, val in _sample_sockets(ns).items():
                    old = peaks[ns].get(key, (0, 0))
                    peaks[ns][key] = (max(old[0], val[0]), max(old[1], val[1]))
            time.sleep(0.2)

    def spawn(ns: str, argv: list[str], name: str) -> subprocess.Popen[bytes]:
        log = (tmp_path / f"{name}.log").open("wb")
        p = subprocess.Popen(
            ["ip", "netns", "exec", ns, *argv], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT
        )
        procs.append(p)
        return p

    thread = threading.Thread(target=sampler, daemon=True)
    try:
        spawn(hosts[0], [*py, "swarm_runtime.cli", "router", "--listen", router_ep], "router")
        time.sleep(1.5)
        for d, h in agent_host.items():
            spawn(
                hosts[h],
                [
                    *py,
                    "agents",
                    "--id",
                    str(d),
                    "--scenario",
                    str(sc),
                    "--connect",
                    router_ep,
                    "--run-id",
                    "ns",
                    "--stats-out",
                    str(tmp_path / f"agent-{d}.json"),
                ],
                f"agent-{d}",
            )
        thread.start()
        world = spawn(
            hosts[0],
            [*py, "swarm_runtime.cli", "world", str(sc), "--connect", router_ep, "--run-id", "ns"],
            "world",
        )
        assert world.wait(timeout=120) == 0, (tmp_path / "world.log").read_text()
        for p in procs[1:-1]:
            p.wait(timeout=30)
    finally:
        stop.set()
        for p in procs:  # only what this test started
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        thread.join(timeout=5) if thread.is_alive() else None
    stats = {d: json.loads((tmp_path / f"agent-{d}.json").read_text()) for d in agent_host}
    for d, s in stats.items():
        assert s["frames"] == n_frames, f"agent {d} estimated {s['frames']} of {n_frames}"
    report = [f"encoding {encoding}"]
    checks: list[tuple[int, int, int, int]] = []
    for h in (1, 2, 3):
        ns = hosts[h]
        wire = [v for d in agent_host if agent_host[d] == h for v in stats[d]["wire"].values()]
        app_tx, n_tx = sum(v[0] for v in wire), sum(v[1] for v in wire)
        app_rx, n_rx = sum(v[2] for v in wire), sum(v[3] for v in wire)
        k_tx = sum(v[0] for v in peaks[ns].values())
        k_rx = sum(v[1] for v in peaks[ns].values())
        i_tx, i_rx = _iface_bytes(ns)
        assert k_tx > 0 and k_rx > 0 and n_tx > 0 and n_rx > 0, f"host {h}: no traffic"
        # the per-message overhead that would make the meter equal the kernel's count
        implied_tx = TX_OVERHEAD_BYTES_PER_MSG + (k_tx - app_tx) / n_tx
        implied_rx = RX_OVERHEAD_BYTES_PER_MSG + (k_rx - app_rx) / n_rx
        report.append(
            f"host {h}: meter tx {app_tx} rx {app_rx} | tcp payload tx {k_tx} rx {k_rx} | "
            f"interface tx {i_tx} rx {i_rx} | meter/tcp tx {app_tx / k_tx - 1:+.1%} "
            f"rx {app_rx / k_rx - 1:+.1%} | msgs tx {n_tx} rx {n_rx} | implied overhead "
            f"tx {implied_tx:.1f} rx {implied_rx:.1f} B/msg"
        )
        checks.append((app_tx, k_tx, app_rx, k_rx))
    print("\n".join(report))
    out = os.environ.get("SWARM_NETNS_REPORT")
    if out:  # appended: one block per encoding
        with Path(out).open("a", encoding="utf-8") as f:
            f.write("\n".join(report) + "\n")
    for line, (app_tx, k_tx, app_rx, k_rx) in zip(report[1:], checks, strict=True):
        assert abs(app_tx - k_tx) <= 0.15 * k_tx, line
        assert abs(app_rx - k_rx) <= 0.15 * k_rx, line


def test_a_deployed_tls_swarm_recorded_by_swarm_record_matches_the_launcher(
    hosts: list[str], tmp_path: Path
) -> None:
    """Router (with the ACL) and world on host 0, the five agents on hosts 1-3, `swarm
    record` on host 3 as the read-only `recorder` identity, all over mutual TLS: the run
    directory it writes has the launcher's figures (a local `swarm run` of the scenario):
    the same RPE and matches, comm within 5%."""
    sc = tmp_path / "scenario.yaml"
    sc.write_text((SCENARIO % "compact").replace("mode: realtime", "mode: lockstep"))
    certs, endpoint = tmp_path / "certs", "tls/10.77.0.1:7447"
    swarm = [sys.executable, "-m", "swarm_runtime.cli"]
    made = subprocess.run(
        [*swarm, "certs", "--drones", "5", "--out", str(certs), "--host", "10.77.0.1"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    tls = ["--connect", endpoint, "--tls-dir", str(certs)]
    procs: list[subprocess.Popen[bytes]] = []

    def spawn(ns: str, argv: list[str], name: str) -> subprocess.Popen[bytes]:
        log = (tmp_path / f"{name}.log").open("wb")
        p = subprocess.Popen(
            ["ip", "netns", "exec", ns, *argv], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT
        )
        procs.append(p)
        return p

    try:
        router = [*swarm, "router", "--listen", endpoint, "--tls-dir", str(certs)]
        acl = ["--identity", "router", "--acl-run", "ns", "--acl-drones", "5"]
        spawn(hosts[0], [*router, *acl], "router")
        time.sleep(1.5)
        recorder = spawn(hosts[3], [*swarm, "record", str(sc), *tls, "--identity", "recorder",
                                    "--run-id", "ns", "--out", str(tmp_path / "recorded")],
                         "recorder")  # fmt: skip
        for d, h in AGENT_HOST.items():
            spawn(hosts[h], [sys.executable, "-m", "agents", "--id", str(d), "--scenario",
                             str(sc), *tls, "--run-id", "ns"], f"agent-{d}")  # fmt: skip
        time.sleep(1.0)
        world = spawn(hosts[0], [*swarm, "world", str(sc), *tls, "--identity", "world",
                                 "--run-id", "ns"], "world")  # fmt: skip
        assert world.wait(timeout=180) == 0, (tmp_path / "world.log").read_text()[-2000:]
        assert recorder.wait(timeout=60) == 0, (tmp_path / "recorder.log").read_text()[-2000:]
    finally:
        for p in procs:  # only what this test started
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    local = subprocess.run(
        [*swarm, "run", str(sc), "--set", "network.run_id=ns", "--out", str(tmp_path / "local")],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert local.returncode == 0, local.stderr[-2000:]
    a = json.loads((tmp_path / "local" / "metrics.json").read_text())
    b = json.loads((tmp_path / "recorded" / "metrics.json").read_text())
    assert b["finished"] and b["frames_finished"] == a["frames_finished"] == 100
    assert b["rpe_rmse_m"] == a["rpe_rmse_m"] and b["match"] == a["match"]
    for key in ("mean_tx_bytes_per_s", "mean_rx_bytes_per_s"):
        assert abs(b["comm"][key] - a["comm"][key]) <= 0.05 * a["comm"][key], key
    ca, cb = a["comm"], b["comm"]
    print(f"comm tx / rx [B/s]: recorded {cb['mean_tx_bytes_per_s']:.0f} / "
          f"{cb['mean_rx_bytes_per_s']:.0f}, launcher {ca['mean_tx_bytes_per_s']:.0f} / "
          f"{ca['mean_rx_bytes_per_s']:.0f}")  # fmt: skip
