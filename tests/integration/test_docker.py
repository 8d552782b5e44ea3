"""Docker for real: the image, built here on a base from Debian's packages, flies a swarm.

``docker/build-base.sh`` builds the base and ``docker/Dockerfile`` the image on it (once
per session; Docker's cache makes a rebuild of unchanged sources take seconds). Then
``docker/compose.yaml`` runs the router, the recorder (``swarm record``), the world and
the five agents of ``scenarios/demo.yaml`` as containers on the project's Docker network:
once over TCP and once with ``docker/compose.tls.yaml`` on top (mutual TLS, the router's
ACL). Each flight must end with every container exited 0, every agent's telemetry of
every frame recorded, no lockstep barrier timed out, and the RPE of the recorded run
directory within 10% of ``swarm run`` of the same scenario on this machine. The image
must be at most 400 MB, without torch, with the bytecode of what an agent imports.

Starts dockerd when none runs, and stops it again, also when a check fails; removes every
container and network it made, and the images its builds replaced. It keeps, for the next
run: the images swarm-base:bookworm, swarm-runtime:0.1.0 and swarm-runtime:0.1.0-build
(the build stage: the cache of the next build) and the base's root file system tarball
(docker/README.md, "What the test keeps"). Skips, saying why, only where Docker
cannot run at all: no engine (``make test`` installs one as root, docker/ensure-tools.sh)
and no root with apt-get to install and start it.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from swarm_runtime.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
DOCKER = ROOT / "docker"
SWARM = [sys.executable, "-m", "swarm_runtime.cli"]
SCENARIO = "demo"  # five drones
SETS = ["--set", "duration_s=10"]  # 100 frames: the whole test stays within minutes
MAX_IMAGE_BYTES = 400_000_000  # the agent image, as `docker images` counts it
RPE_TOLERANCE = 0.10  # containers against the same scenario run locally (relative)
FLIGHT_TIMEOUT_S = 300  # [s] from `up` until the world and every agent exited
BUILD_STAGE_LABEL = "org.swarm-runtime.stage=build"  # docker/Dockerfile's build stage
pytestmark = [pytest.mark.docker, pytest.mark.slow, pytest.mark.timeout(1500)]

# Inside the image: what an agent does until it is ready, and one PGO solve
# (benchmarks/startup.py's child); then the modules it imported that have no bytecode
# (the image cannot write any: a missing one is compiled at every start).
BYTECODE_PROBE = r"""
import importlib.util, json, os, sys
sys.argv = ["startup", "/app/scenarios/forest-16.yaml", "learned", "17447"]
sys.path.insert(0, "/app")
from benchmarks.startup import CHILD
exec(CHILD)
print(json.dumps(sorted(
    f for m in list(sys.modules.values())
    if (f := getattr(m, "__file__", None)) and f.endswith(".py")
    and not os.path.exists(importlib.util.cache_from_source(f))
)))
"""


def _sh(
    argv: list[str], timeout: float, env: dict[str, str] | None = None, check: bool = True
) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(
        argv, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    if check and res.returncode != 0:
        out = (res.stdout + res.stderr)[-4000:]
        pytest.fail(f"{shlex.join(argv)} exited {res.returncode}:\n{out}", pytrace=False)
    return res


def _docker_up() -> bool:
    if shutil.which("docker") is None:
        return False
    return subprocess.run(["docker", "info"], capture_output=True, timeout=60).returncode == 0


def _compose_command() -> list[str] | None:
    """Compose v1 (Debian's docker-compose 1.29) or v2 (the docker CLI plugin)."""
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if shutil.which("docker") is None:
        return None
    v2 = subprocess.run(["docker", "compose", "version"], capture_output=True, timeout=60)
    return ["docker", "compose"] if v2.returncode == 0 else None


def _start_dockerd(log: Path) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        ["dockerd"], stdout=log.open("wb"), stderr=subprocess.STDOUT, start_new_session=True
    )
    deadline = time.monotonic() + 60
    while not _docker_up():
        if proc.poll() is not None or time.monotonic() > deadline:
            _stop_dockerd(proc)
            pytest.fail(f"dockerd did not come up:\n{log.read_text()[-3000:]}", pytrace=False)
        time.sleep(0.5)
    return proc


def _stop_dockerd(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM: dockerd stops its containers and its containerd, then exits."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def compose(tmp_path_factory: pytest.TempPathFactory) -> Iterator[list[str]]:
    """The compose command, with a Docker daemon running (started here when none is, and
    stopped again at the end)."""
    command, running, root = _compose_command(), _docker_up(), os.geteuid() == 0
    have = {
        "docker": shutil.which("docker"),
        "docker-compose": command,
        "a running Docker daemon (dockerd, as root)": running or (root and shutil.which("dockerd")),
    }
    missing = [name for name, ok in have.items() if not ok]
    if missing and not (root and shutil.which("apt-get")):
        pytest.skip(
            f"Docker cannot run here: no {', '.join(missing)}; installing and starting it "
            "needs root with apt-get (docker/ensure-tools.sh, run by make test)"
        )
    assert not missing and command, f"no {missing}: `make test` installs them as root"
    daemon = None if running else _start_dockerd(tmp_path_factory.mktemp("dockerd") / "log")
    try:
        yield command
    finally:
        if daemon is not None:
            _stop_dockerd(daemon)


def _image_id(name: str) -> str | None:
    res = _sh(["docker", "image", "inspect", "-f", "{{.Id}}", name], timeout=60, check=False)
    return res.stdout.strip() if res.returncode == 0 else None


@pytest.fixture(scope="module")
def image(compose: list[str]) -> str:
    """compose.yaml's image, built on the base of docker/build-base.sh."""
    services = yaml.safe_load((DOCKER / "compose.yaml").read_text(encoding="utf-8"))["services"]
    (name,) = {svc["image"] for svc in services.values()}
    base = _sh(["docker/build-base.sh"], timeout=900).stdout.strip().splitlines()[-1]
    old = _image_id(name)
    build = ["docker", "build", "--rm", "--force-rm", "-f", "docker/Dockerfile"]
    build += ["--build-arg", f"BASE={base}"]
    # the build stage first, tagged: the cache of the next build (pip's downloads)
    _sh([*build, "--target", "build", "-t", f"{name}-build", "."], timeout=1200)
    _sh([*build, "-t", name, "."], timeout=600)
    if old not in (None, _image_id(name)):  # the image this build replaced
        _sh(["docker", "image", "rm", str(old)], timeout=60, check=False)
    # build stages that this one replaced (untagged now)
    stale = ["--filter", f"label={BUILD_STAGE_LABEL}", "--filter", "dangling=true"]
    _sh(["docker", "image", "prune", "-f", *stale], timeout=120, check=False)
    return name


@pytest.fixture(scope="module")
def local_metrics(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """metrics.json of ``swarm run`` of the scenario on this machine (lockstep)."""
    out = tmp_path_factory.mktemp("local") / "run"
    _sh([*SWARM, "run", f"scenarios/{SCENARIO}.yaml", *SETS, "--out", str(out)], timeout=600)
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    return metrics


def _containers(project: str, kind: str = "ps") -> list[str]:
    """Ids of the project's containers (``ps``) or networks (``network``), running or not."""
    argv = ["docker", "network", "ls"] if kind == "network" else ["docker", "ps", "-a"]
    argv += ["-q", "--filter", f"label=com.docker.compose.project={project}"]
    return _sh(argv, timeout=60).stdout.split()


def _container(project: str, service: str) -> str:
    res = _sh(
        ["docker", "ps", "-aq", "--filter", f"label=com.docker.compose.project={project}",
         "--filter", f"label=com.docker.compose.service={service}"],
        timeout=60,
    )  # fmt: skip
    ids = res.stdout.split()
    assert len(ids) == 1, f"{service}: containers {ids}"
    return ids[0]


def _fly(compose: list[str], files: list[str], tmp: Path, env: dict[str, str]) -> Path:
    """Run the scenario with the compose ``files``; the recorded run directory."""
    project = f"swarmtest{os.getpid()}{len(files)}"
    runs = tmp / "runs"
    runs.mkdir()
    env = {
        **os.environ,
        "SWARM_SCENARIO": SCENARIO,
        "SWARM_SET": shlex.join(SETS),
        "SWARM_RUNS": str(runs),
        "SWARM_UID": str(os.getuid()),  # who may write runs/ and read the keys
        "SWARM_GID": str(os.getgid()),
        **env,
    }
    cmd = [*compose, "-p", project, *[a for f in files for a in ("-f", str(DOCKER / f))]]
    drones = load_scenario(ROOT / "scenarios" / f"{SCENARIO}.yaml", SETS[1::2]).n_drones
    services = ["recorder", "world", *[f"agent-{i}" for i in range(drones)]]
    try:
        _sh([*cmd, "up", "-d", "--no-build", *services], timeout=300, env=env)
        ids = [_container(project, s) for s in services]
        codes = _sh(["docker", "wait", *ids], timeout=FLIGHT_TIMEOUT_S).stdout.split()
        exited = dict(zip(services, codes, strict=True))
    finally:
        logs = _sh([*cmd, "logs", "--no-color"], timeout=120, env=env, check=False).stdout
        (tmp / "compose.log").write_text(logs)
        _sh([*cmd, "down", "--volumes", "--remove-orphans"], timeout=300, env=env, check=False)
    assert set(exited.values()) == {"0"}, f"exit codes {exited}:\n{logs[-6000:]}"
    assert not _containers(project) and not _containers(project, "network"), "left behind"
    stats = re.search(r"world done: WorldStats\((.*)\)", logs)
    assert stats and "barrier_timeouts=0," in stats[1], f"world: {stats}\n{logs[-3000:]}"
    (run_dir,) = runs.iterdir()
    return run_dir


def _check_run(run_dir: Path, local: dict[str, Any], network: str) -> dict[str, Any]:
    """Every agent finished every frame, its telemetry came through, and the RPE is the
    local run's within RPE_TOLERANCE; the recorder listened on ``network``."""
    m: dict[str, Any] = json.loads((run_dir / "metrics.json").read_text())
    assert m["finished"] and m["frames"] == m["frames_planned"] == local["frames"], m
    assert m["mode"] == local["mode"] == "lockstep", (m["mode"], local["mode"])
    with (run_dir / "frames.csv").open() as f:  # one row per agent-frame telemetry
        done = {(int(r["frame"]), int(r["agent"])) for r in csv.DictReader(f)}
    every = {(k, i) for k in range(local["frames"]) for i in range(local["drones"])}
    assert done == every, f"agent-frames missing: {sorted(every - done)[:20]}"
    assert sorted(m["comm"]["per_agent"]) == [str(i) for i in range(local["drones"])]
    rpe, ref = m["rpe_rmse_m"], local["rpe_rmse_m"]
    assert abs(rpe - ref) <= RPE_TOLERANCE * ref, f"RPE {rpe:.4f} m in containers, {ref:.4f} m"
    assert json.loads((run_dir / "run.json").read_text())["network"] == f"recorder {network}"
    return m


def test_image_is_small_without_torch(image: str) -> None:
    size = int(_sh(["docker", "image", "inspect", "-f", "{{.Size}}", image], timeout=60).stdout)
    assert size <= MAX_IMAGE_BYTES, f"{image}: {size / 1e6:.0f} MB"
    run = ["docker", "run", "--rm", "--entrypoint", "python", image, "-c"]
    torch = "import importlib.util as u; print(u.find_spec('torch') is not None)"
    assert _sh([*run, torch], timeout=120).stdout.strip() == "False"
    _sh(["docker", "run", "--rm", image, "--help"], timeout=120)
    probe = _sh([*run, BYTECODE_PROBE], timeout=300).stdout.strip().splitlines()
    assert json.loads(probe[-1]) == [], "modules an agent imports without bytecode"


def test_compose_swarm_matches_the_local_run(
    image: str, compose: list[str], local_metrics: dict[str, Any], tmp_path: Path
) -> None:
    run_dir = _fly(compose, ["compose.yaml"], tmp_path, {})
    m = _check_run(run_dir, local_metrics, "tcp/router:7447")
    print(f"RPE local {local_metrics['rpe_rmse_m']:.4f} m, containers {m['rpe_rmse_m']:.4f} m")


def test_compose_tls_swarm_matches_the_local_run(
    image: str, compose: list[str], local_metrics: dict[str, Any], tmp_path: Path
) -> None:
    certs = tmp_path / "certs"
    _sh([*SWARM, "certs", "--drones", "8", "--out", str(certs), "--host", "router"], timeout=120)
    (certs / "ca-key.pem").unlink()  # not needed at run time: not mounted into containers
    run_dir = _fly(
        compose, ["compose.yaml", "compose.tls.yaml"], tmp_path, {"SWARM_CERTS": str(certs)}
    )
    m = _check_run(run_dir, local_metrics, "tls/router:7447")
    print(f"RPE local {local_metrics['rpe_rmse_m']:.4f} m, TLS {m['rpe_rmse_m']:.4f} m")
    with contextlib.suppress(OSError):
        shutil.rmtree(certs)  # the private keys
