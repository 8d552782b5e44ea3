"""Static checks of docker/, next to the real run of tests/integration/test_docker.py.

These need no Docker engine, so they run everywhere and pin what can be checked without
one:

- every compose service's ``command`` (argv for the image's ENTRYPOINT ``swarm``, after
  compose's ``${VAR:-default}`` interpolation and shell-like splitting) parses with the
  real CLI parser, ``swarm_runtime.cli.build_parser()``, as it is at test time;
- the services agree with each other (router endpoint, run id, scenario, the overrides of
  ``${SWARM_SET}`` and so the timing mode) and with the scenario (one agent per drone,
  ids in range), the recorder's run directory lands on the host, and the TLS override
  covers every service; no file has a top-level ``name:`` (Compose v1.29 rejects it);
- the Dockerfile installs what the Makefile installs for running (the package and its
  runtime extras; not the test-only extras of :data:`TEST_EXTRAS`, which the package
  must not import); torch, pinned and from the CPU index as in the Makefile, only when
  the build asks for it (``WITH_TORCH=true``), and no process of the swarm imports it; a
  non-root user, a HEALTHCHECK and ENTRYPOINT ["swarm"];
- the root .dockerignore (the build context is the repository root) keeps out local
  environments, run output and certificates, and keeps in what the build needs.

``docker/compose.yaml`` is the base file; every other ``docker/compose.*.yaml`` is an
override used on top of it (``-f docker/compose.yaml -f docker/compose.tls.yaml``).
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import importlib.metadata
import io
import json
import posixpath
import re
import shlex
import subprocess
import sys
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from fnmatch import fnmatch
from pathlib import Path
from typing import Any

import pytest
import yaml
from packaging.requirements import Requirement

from swarm_runtime.cli import build_parser
from swarm_runtime.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
DOCKER = ROOT / "docker"
DOCKERFILE = DOCKER / "Dockerfile"
BASE_COMPOSE = DOCKER / "compose.yaml"
OVERRIDES = sorted(DOCKER.glob("compose.*.yaml"))
ENDPOINT = re.compile(r"^(?P<proto>tcp|tls|udp|quic)/(?P<host>[^:/]+):(?P<port>\d+)$")
CLIENT_COMMANDS = {"world", "agent", "monitor", "record"}
SCENARIO_COMMANDS = {"world", "agent", "record"}  # they read the scenario (and --set)
IDENTITY = {"record": "recorder"}  # the certificate of a command, where not its name
# compose's interpolation: ${VAR:-default}, ${VAR-default}, ${VAR}, $VAR and $$ (a "$")
VARIABLE = re.compile(r"\$(?:\$|\{(\w+)(?:(:?-)([^}]*))?\}|(\w+))")
# extras the Makefile installs for the test suite only, which the image (it runs drones)
# leaves out: dev (pytest, ruff, mypy, ...) and evo (tests/swarm_runtime/test_tum.py
# cross-checks our RPE with it)
TEST_EXTRAS = frozenset({"dev", "evo"})
# Extras for tools that run beside the swarm, on the user's machine, not in the image: the
# viewer, the Foxglove channels of --record and the ROS 2 bridge (docs/view.md); only the
# package's swarm_runtime/view/ imports them (a test below checks that), lazily.
HOST_EXTRAS = frozenset({"view"})
# the host tools: the view and the dataset importers (swarm import, swarm uwb-errors) run on
# a workstation beside the swarm, never in the image
HOST_PACKAGES = ("swarm_runtime/view/", "swarm_runtime/datasets/")


# --------------------------------------------------------------------------- compose


def _interpolate(value: Any, env: Mapping[str, str]) -> Any:
    """``value`` (a loaded compose file or part of it) with compose's variable
    substitution done in every string, from ``env``."""
    if isinstance(value, dict):
        return {k: _interpolate(v, env) for k, v in value.items()}
    if isinstance(value, list):
        return [_interpolate(v, env) for v in value]
    if not isinstance(value, str):
        return value

    def sub(m: re.Match[str]) -> str:
        name, op, default = m[1] or m[4], m[2], m[3] or ""
        if name is None:
            return "$"  # $$
        if op == ":-":
            return env.get(name) or default
        if op == "-":
            return env.get(name, default)
        return env.get(name, "")

    return VARIABLE.sub(sub, value)


def _load_yaml(path: Path, env: Mapping[str, str] | None = None) -> dict[str, Any]:
    """A compose file, interpolated from ``env`` (default: none set, so every default)."""
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    assert isinstance(data, dict), f"{path}: not a YAML mapping"
    assert isinstance(data.get("services"), dict), f"{path}: no services mapping"
    return dict(_interpolate(data, env or {}))


def _configs(env: Mapping[str, str]) -> list[tuple[str, dict[str, dict[str, Any]]]]:
    """(name, services) of the base file alone and of the base file plus each override."""
    base = _load_yaml(BASE_COMPOSE, env)["services"]
    out = [(BASE_COMPOSE.name, base)]
    for path in OVERRIDES:
        over = _load_yaml(path, env)["services"]
        merged = {name: {**svc, **(over.get(name) or {})} for name, svc in base.items()}
        out.append((f"{BASE_COMPOSE.name}+{path.name}", merged))
    return out


CONFIGS = _configs({})
CONFIG_IDS = [name for name, _ in CONFIGS]
# overrides for every process that reads the scenario (docker/compose.yaml: SWARM_SET)
SET_ENV = {"SWARM_SET": "--set mode=realtime --set duration_s=3"}
SET_CONFIGS = _configs(SET_ENV)


def _argv(name: str, svc: dict[str, Any]) -> list[str]:
    cmd = svc.get("command")
    assert cmd is not None, f"service {name}: no command"
    if isinstance(cmd, str):
        return shlex.split(cmd)  # what compose does with a string command
    assert isinstance(cmd, list), f"service {name}: command is neither a list nor a string"
    return [str(x) for x in cmd]


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace | str:
    """The Namespace, or why argparse refused ``argv`` (its last stderr line)."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            return parser.parse_args(argv)
    except SystemExit as exc:
        lines = err.getvalue().strip().splitlines()
        return f"exit {exc.code}: {lines[-1] if lines else 'no message'}"


def _parsed(services: dict[str, dict[str, Any]]) -> dict[str, argparse.Namespace]:
    """Every service's parsed command; fails listing every service whose command is refused."""
    parser = build_parser()
    out: dict[str, argparse.Namespace] = {}
    failures = []
    for name, svc in services.items():
        argv = _argv(name, svc)
        result = _parse(parser, argv)
        if isinstance(result, str):
            failures.append(f"  {name}: swarm {shlex.join(argv)}\n    -> {result}")
        else:
            out[name] = result
    if failures:
        pytest.fail(
            "compose commands that `swarm` (build_parser()) does not accept:\n"
            + "\n".join(failures),
            pytrace=False,
        )
    return out


def _by_command(parsed: dict[str, argparse.Namespace], command: str) -> dict[str, Any]:
    return {name: ns for name, ns in parsed.items() if ns.command == command}


def _endpoint(value: str, where: str) -> re.Match[str]:
    m = ENDPOINT.match(value)
    assert m, f"{where}: {value!r} is not a Zenoh endpoint proto/host:port"
    return m


@pytest.mark.parametrize("config", CONFIGS, ids=CONFIG_IDS)
def test_every_service_command_parses(config: tuple[str, dict[str, dict[str, Any]]]) -> None:
    _parsed(config[1])


def test_compose_has_the_swarm_services() -> None:
    base = _load_yaml(BASE_COMPOSE)["services"]
    parsed = _parsed(base)
    commands = {name: ns.command for name, ns in parsed.items()}
    assert commands.get("router") == "router", commands
    assert commands.get("world") == "world", commands
    assert commands.get("monitor") == "monitor", commands
    assert commands.get("recorder") == "record", commands
    agents = {n for n, c in commands.items() if c == "agent"}
    assert agents, "no agent services"
    for name in agents:
        assert name == f"agent-{parsed[name].id}", f"{name} runs --id {parsed[name].id}"


@pytest.mark.parametrize("path", [BASE_COMPOSE, *OVERRIDES], ids=lambda p: p.name)
def test_no_top_level_name(path: Path) -> None:
    """Compose v1.29 (Debian's docker-compose) rejects a top-level ``name:``; the project
    is named by ``-p`` or the folder, with Compose v1 and v2 alike."""
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    assert "name" not in data, f"{path.name}: top-level name: (Compose v1.29 refuses the file)"


@pytest.mark.parametrize("path", OVERRIDES, ids=[p.name for p in OVERRIDES])
def test_override_replaces_every_command(path: Path) -> None:
    """compose replaces `command` whole: an override that skips a service leaves it on tcp/."""
    base = set(_load_yaml(BASE_COMPOSE)["services"])
    over = _load_yaml(path)["services"]
    assert set(over) <= base, f"{path.name}: services not in compose.yaml: {set(over) - base}"
    missing = sorted(name for name in base if "command" not in (over.get(name) or {}))
    assert not missing, f"{path.name}: no command for {missing}"


def test_compose_builds_the_image_from_the_repo_root() -> None:
    services = _load_yaml(BASE_COMPOSE)["services"]
    images = {svc.get("image") for svc in services.values()}
    assert len(images) == 1, f"services use different images: {images}"
    for name, svc in services.items():
        build = svc.get("build")
        assert isinstance(build, dict), f"{name}: no build section (up would try to pull)"
        context = (DOCKER / build.get("context", ".")).resolve()
        assert context == ROOT, f"{name}: build context {context}, expected {ROOT}"
        assert (context / build["dockerfile"]).resolve() == DOCKERFILE, name
        assert svc.get("entrypoint") in (None, ["swarm"]), f"{name}: entrypoint overridden"


@pytest.mark.parametrize("config", CONFIGS, ids=CONFIG_IDS)
def test_clients_wait_for_a_healthy_router(config: tuple[str, dict[str, dict[str, Any]]]) -> None:
    _, services = config
    parsed = _parsed(services)
    routers = _by_command(parsed, "router")
    assert list(routers) == ["router"], f"expected one router service: {list(routers)}"
    health = services["router"].get("healthcheck") or {}
    assert health.get("test") and not health.get("disable"), "router: no healthcheck"
    port = _endpoint(parsed["router"].listen[0], "router --listen")["port"]
    assert port in json.dumps(health["test"]), f"router healthcheck does not probe port {port}"
    for name, ns in parsed.items():
        if ns.command in CLIENT_COMMANDS:
            dep = (services[name].get("depends_on") or {}).get("router")
            assert isinstance(dep, dict), f"{name}: depends_on router needs a condition"
            assert dep.get("condition") == "service_healthy", f"{name}: {dep}"


@pytest.mark.parametrize("config", CONFIGS, ids=CONFIG_IDS)
def test_clients_connect_to_the_router_endpoint(
    config: tuple[str, dict[str, dict[str, Any]]],
) -> None:
    _, services = config
    parsed = _parsed(services)
    listen = parsed["router"].listen
    assert len(listen) == 1, f"router --listen {listen}"
    m = _endpoint(listen[0], "router --listen")
    assert m["host"] == "0.0.0.0", "the router must listen on all interfaces of its container"
    expected = f"{m['proto']}/router:{m['port']}"
    for name, ns in parsed.items():
        if ns.command in CLIENT_COMMANDS:
            assert ns.connect == [expected], f"{name}: --connect {ns.connect}, want {expected}"


def _volumes(svc: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """(source, container path, read-only) of each of a service's volumes."""
    out = []
    for vol in svc.get("volumes") or []:
        if isinstance(vol, str):
            parts = vol.split(":")
            out.append((parts[0], parts[1], "ro" in parts[2:]))
        else:
            out.append((vol.get("source", ""), vol.get("target", ""), bool(vol.get("read_only"))))
    return out


def _certs_mount(name: str, svc: dict[str, Any]) -> str:
    """Container path of the read-only docker/certs bind mount of ``svc``."""
    for source, target, ro in _volumes(svc):
        if (DOCKER / source).resolve() == DOCKER / "certs":
            assert ro, f"{name}: {source}:{target} must be read-only"
            return target
    raise AssertionError(f"{name}: no read-only mount of docker/certs")


@pytest.mark.parametrize("config", CONFIGS, ids=CONFIG_IDS)
def test_tls_settings(config: tuple[str, dict[str, dict[str, Any]]]) -> None:
    """All or nothing: tls/ endpoints, the mounted certs and each process's own identity."""
    _, services = config
    parsed = _parsed(services)
    tls = _endpoint(parsed["router"].listen[0], "router --listen")["proto"] == "tls"
    for name, ns in parsed.items():
        tls_dir = getattr(ns, "tls_dir", None)
        if not tls:
            assert tls_dir is None, f"{name}: --tls-dir without tls/ endpoints"
            continue
        assert tls_dir == _certs_mount(name, services[name]), f"{name}: --tls-dir {tls_dir}"
        want = f"drone-{ns.id}" if ns.command == "agent" else IDENTITY.get(ns.command, ns.command)
        assert ns.identity == want, f"{name}: --identity {ns.identity}, want {want}"


def _app_dir() -> str:
    """The folder of the image where the Dockerfile copies the repository."""
    app = _dockerfile_state().app_dir
    assert app, "the Dockerfile copies no `.` (the repository) into the image"
    return app


def _workdir() -> str:
    """The image's working directory (where relative paths of a command resolve)."""
    return _dockerfile_state().workdir


def _host_path(container_path: str, where: str) -> Path:
    app = _app_dir()
    assert posixpath.isabs(container_path), f"{where}: {container_path} is not absolute"
    rel = posixpath.relpath(posixpath.normpath(container_path), app)
    assert not rel.startswith(".."), f"{where}: {container_path} is outside {app}"
    return ROOT / rel


@pytest.mark.parametrize("config", CONFIGS, ids=CONFIG_IDS)
def test_scenario_run_id_and_agent_ids(config: tuple[str, dict[str, dict[str, Any]]]) -> None:
    _, services = config
    parsed = _parsed(services)
    worlds = _by_command(parsed, "world")
    agents = _by_command(parsed, "agent")
    assert len(worlds) == 1, f"expected one world: {list(worlds)}"
    readers = [ns for ns in parsed.values() if ns.command in SCENARIO_COMMANDS]
    scenarios = {ns.scenario for ns in readers}
    assert len(scenarios) == 1, f"world, agents, recorder use different scenarios: {scenarios}"
    (scenario,) = scenarios
    path = _host_path(scenario, "scenario")
    assert path.parent == ROOT / "scenarios", f"{scenario} is not a shipped scenario"
    assert path.is_file(), f"{scenario}: no {path.relative_to(ROOT)} in the repository"
    sc = load_scenario(path)
    run_ids = {name: ns.run_id for name, ns in parsed.items() if ns.command in CLIENT_COMMANDS}
    assert len(set(run_ids.values())) == 1 and None not in run_ids.values(), run_ids
    ids = [ns.id for ns in agents.values()]
    assert len(ids) == len(set(ids)), f"duplicate agent ids: {sorted(ids)}"
    outside = sorted(i for i in ids if not 0 <= i < sc.n_drones)
    assert not outside, f"agent ids {outside} outside 0..{sc.n_drones - 1} ({sc.name})"
    acl_run = getattr(parsed["router"], "acl_run", None)
    if acl_run is not None:  # the router's ACL must admit this run and every drone
        assert acl_run == run_ids["world"], f"router --acl-run {acl_run}, run id {run_ids}"
        assert parsed["router"].acl_drones >= sc.n_drones, "router --acl-drones too small"
    late = {j.drone for j in sc.faults.late_joins}
    missing = sorted(set(range(sc.n_drones)) - late - set(ids))
    assert not missing, f"{sc.name}: the world would wait for drones {missing}: no service"


@pytest.mark.parametrize("config", SET_CONFIGS, ids=[name for name, _ in SET_CONFIGS])
def test_every_process_runs_the_same_overrides(
    config: tuple[str, dict[str, dict[str, Any]]],
) -> None:
    """One timing mode (and scenario) for the whole run: the world, every agent and the
    recorder get the same ``--set`` overrides (``${SWARM_SET}``), and the world no ``--mode``
    of its own (an agent's ``--mode`` is its Zenoh session's, not lockstep/realtime)."""
    _, services = config
    parsed = _parsed(services)
    want = shlex.split(SET_ENV["SWARM_SET"])[1::2]
    sets = {n: ns.set for n, ns in parsed.items() if ns.command in SCENARIO_COMMANDS}
    differ = {n: s for n, s in sets.items() if s != want}
    assert not differ, f"SWARM_SET={SET_ENV['SWARM_SET']!r} gives {want}, but: {differ}"
    for name, ns in _by_command(parsed, "world").items():
        assert ns.mode is None, f"{name}: --mode {ns.mode} for the world only; use SWARM_SET"


@pytest.mark.parametrize("config", CONFIGS, ids=CONFIG_IDS)
def test_recorder_writes_to_the_host_and_the_world_waits_for_it(
    config: tuple[str, dict[str, dict[str, Any]]],
) -> None:
    """``swarm record``'s run directory lands in a host folder (a bind mount), not in the
    container, and the world starts publishing only once the recorder is connected."""
    _, services = config
    parsed = _parsed(services)
    assert list(_by_command(parsed, "record")) == ["recorder"], "expected one recorder"
    out = parsed["recorder"].out or "runs"  # default: runs/<name>-recorded-<time>
    out = posixpath.normpath(posixpath.join(_workdir(), out))
    targets = [target for _, target, ro in _volumes(services["recorder"]) if not ro]
    assert any(out == t or out.startswith(t.rstrip("/") + "/") for t in targets), (
        f"recorder writes {out}, which no writable volume mounts ({targets}): lost with it"
    )
    health = services["recorder"].get("healthcheck") or {}
    assert health.get("test") and not health.get("disable"), "recorder: no healthcheck"
    dep = (services["world"].get("depends_on") or {}).get("recorder") or {}
    assert dep.get("condition") == "service_healthy", f"world: depends_on recorder {dep}"


# ------------------------------------------------------------------------ Dockerfile


def _instructions(text: str) -> list[tuple[str, str]]:
    """(KEYWORD, arguments) of each Dockerfile instruction, continuations joined."""
    out: list[tuple[str, str]] = []
    buf = ""
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue  # blank and comment lines, also inside a continuation
        if line.endswith("\\"):
            buf += line[:-1] + " "
            continue
        keyword, _, rest = (buf + line).partition(" ")
        out.append((keyword.upper(), rest.strip()))
        buf = ""
    return out


# pip options whose value is the next argument (and so not a requirement)
PIP_VALUE_OPTIONS = {
    "-i",
    "--index-url",
    "--extra-index-url",
    "-r",
    "--requirement",
    "-c",
    "--constraint",
    "-f",
    "--find-links",
    "-t",
    "--target",
    "--prefix",
    "--root",
    "--trusted-host",
    "--cache-dir",
    "--progress-bar",
    "--platform",
    "--python-version",
}
PACKAGE_SPEC = re.compile(r"^(?P<path>\.|\.?/[^\[]*)(\[(?P<extras>[^\]]*)\])?$")


# `if [ "$WITH_TORCH" = true ]; then ...`: a RUN whose installs a build argument switches on
SWITCH = re.compile(r'\bif \[ "\$\{?(\w+)\}?" = true \]')


@dataclass
class PipInstall:
    specs: list[str]
    options: dict[str, str]
    cwd: str = "."
    switch: str | None = None  # the build argument that must be "true" for it to run


def _commands(shell: str) -> list[list[str]]:
    """The simple commands of a shell line (``a && b; c``), as words (quotes respected)."""
    lexer = shlex.shlex(shell, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    out: list[list[str]] = [[]]
    for word in lexer:
        if word and set(word) <= set(";&|"):
            out.append([])
        else:
            out[-1].append(word)
    return [words for words in out if words]


def _pip_installs(shell: str, cwd: str = ".") -> list[PipInstall]:
    """The `pip install` commands of a shell line (``a && b; c``)."""
    out = []
    for words in _commands(shell):
        for k in range(len(words) - 1):
            # pip, /opt/venv/bin/pip, pip3 and `python -m pip`
            if posixpath.basename(words[k]) in ("pip", "pip3") and words[k + 1] == "install":
                args, specs, options = words[k + 2 :], [], {}
                j = 0
                while j < len(args):
                    arg = args[j]
                    if arg in ("-e", "--editable"):
                        specs.append(args[j + 1])
                        j += 1
                    elif arg in PIP_VALUE_OPTIONS:
                        options[arg] = args[j + 1]
                        j += 1
                    elif arg.startswith("-"):
                        name, _, value = arg.partition("=")
                        options[name] = value
                    else:
                        specs.append(arg)
                    j += 1
                out.append(PipInstall(specs, options, cwd))
                break
    return out


def _torch_pin(installs: list[PipInstall]) -> tuple[int, str] | None:
    for k, inst in enumerate(installs):
        for spec in inst.specs:
            m = re.fullmatch(r"torch==(\S+)", spec)
            if m:
                return k, m.group(1)
    return None


def _package(installs: list[PipInstall]) -> tuple[int, str, set[str]] | None:
    """(index, path resolved against the install's cwd, extras) of the local package install."""
    for k, inst in enumerate(installs):
        for spec in inst.specs:
            m = PACKAGE_SPEC.match(spec)
            if m:
                extras = {e.strip() for e in (m["extras"] or "").split(",") if e.strip()}
                path = posixpath.normpath(posixpath.join(inst.cwd, m["path"]))
                return k, path, extras
    return None


@dataclass
class DockerfileState:
    """What the Dockerfile does with its build arguments' defaults; ``instructions`` are
    those of the image (the last stage), the ``ARG`` defaults substituted."""

    instructions: list[tuple[str, str]]
    installs: list[PipInstall] = field(default_factory=list)
    app_dir: str | None = None
    workdir: str = "/"  # the image's working directory
    args: dict[str, str] = field(default_factory=dict)  # build argument -> its default
    bases: list[str] = field(default_factory=list)  # each FROM's image, as written


def _expand(text: str, values: Mapping[str, str]) -> str:
    """``text`` with the build arguments ``values`` substituted ($NAME, ${NAME})."""

    def sub(m: re.Match[str]) -> str:
        name = m[1] or m[4]
        return values[name] if name in values else m[0]

    return VARIABLE.sub(sub, text)


def _dockerfile_state() -> DockerfileState:
    state = DockerfileState([])
    workdir = "/"
    for keyword, raw in _instructions(DOCKERFILE.read_text(encoding="utf-8")):
        if keyword == "ARG":
            name, _, default = raw.partition("=")
            state.args.setdefault(name.strip(), default.strip().strip('"'))
            continue
        args = _expand(raw, state.args)
        if keyword == "FROM":
            state.bases.append(raw.split()[0])
            state.instructions, workdir = [], "/"  # a new stage
        state.instructions.append((keyword, args))
        if keyword == "WORKDIR":
            workdir = posixpath.join(workdir, args)
        elif keyword in ("COPY", "ADD"):
            words = json.loads(args) if args.startswith("[") else shlex.split(args)
            words = [w for w in words if not w.startswith("--")]
            sources, dest = words[:-1], words[-1]
            if "." in sources or "./" in sources:
                state.app_dir = posixpath.normpath(posixpath.join(workdir, dest))
        elif keyword == "RUN":
            switch = SWITCH.search(raw)
            for inst in _pip_installs(args, workdir):
                inst.switch = switch[1] if switch else None
                state.installs.append(inst)
        state.workdir = workdir
    return state


def _makefile_installs() -> list[PipInstall]:
    text = (ROOT / "Makefile").read_text(encoding="utf-8")
    installs = []
    for line in text.splitlines():
        if line.startswith("\t") and "pip" in line:
            installs += _pip_installs(re.sub(r"\$\(\w+\)/?", "", line.strip()))
    return installs


def test_dockerfile_installs_what_the_makefile_installs() -> None:
    make = _makefile_installs()
    state = _dockerfile_state()
    docker = state.installs
    make_torch, docker_torch = _torch_pin(make), _torch_pin(docker)
    assert make_torch, "the Makefile pins no torch==X (pip install lines)"
    assert docker_torch, "the Dockerfile pins no torch==X in its RUN pip install lines"
    assert docker_torch[1] == make_torch[1], (
        f"torch {docker_torch[1]} in the Dockerfile, {make_torch[1]} in the Makefile"
    )
    index = docker[docker_torch[0]].options
    url = index.get("--index-url") or index.get("-i") or ""
    assert url.rstrip("/").endswith("download.pytorch.org/whl/cpu"), (
        f"torch must come from the CPU index (--index-url), not {url or 'PyPI'}"
    )

    make_pkg, docker_pkg = _package(make), _package(docker)
    assert make_pkg, "the Makefile does not install the package"
    assert docker_pkg, "the Dockerfile does not install the package (pip install . or /app)"
    assert docker_pkg[1] == state.app_dir, (
        f"the Dockerfile installs {docker_pkg[1]}, but copies the repository to {state.app_dir}"
    )
    assert docker_torch[0] < docker_pkg[0], "torch must be installed before the package"
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    declared = set(pyproject["project"].get("optional-dependencies", {}))
    assert docker_pkg[2] <= declared, f"undeclared extras {docker_pkg[2] - declared}"
    runtime_extras = make_pkg[2] - TEST_EXTRAS - HOST_EXTRAS  # not needed in the swarm
    assert runtime_extras <= docker_pkg[2], (
        f"the Makefile installs extras {sorted(runtime_extras - docker_pkg[2])} the image "
        "lacks; if one is test tooling only, add it to TEST_EXTRAS"
    )


def test_torch_only_when_asked() -> None:
    """The agent image has no torch (the agents run the learned matcher with numpy): its
    install runs only when a build argument that defaults to false is true."""
    state = _dockerfile_state()
    pin = _torch_pin(state.installs)
    assert pin, "the Dockerfile pins no torch==X"
    switch = state.installs[pin[0]].switch
    assert switch, 'torch is installed always; guard it with if [ "$WITH_TORCH" = true ]'
    assert state.args.get(switch) != "true", f"ARG {switch} defaults to true"
    for inst in state.installs:  # nothing else brings torch in
        reqs = [Requirement(s) for s in inst.specs if not PACKAGE_SPEC.match(s)]
        assert inst.switch or all(_norm(r.name) != "torch" for r in reqs), inst


def _optional_distributions() -> set[str]:
    """The distributions that only a switched-on build installs (torch: WITH_TORCH=true)."""
    state = _dockerfile_state()
    return {
        _norm(Requirement(spec).name)
        for inst in state.installs
        if inst.switch
        for spec in inst.specs
        if not PACKAGE_SPEC.match(spec)
    }


def test_the_swarm_processes_do_not_import_what_the_image_leaves_out() -> None:
    """The CLI, the agent, the world, the router, the monitor, the recorder and the report
    load without the optional distributions (torch): they import none of them."""
    modules = sorted(
        module
        for module, dists in importlib.metadata.packages_distributions().items()
        if {_norm(d) for d in dists} & _optional_distributions()
    )
    assert modules, "the optional distributions are not installed here: nothing to check"
    code = (
        "import sys; import swarm_runtime.cli as c; c.build_parser(); "
        "import agents.agent, swarm_runtime.world.node, swarm_runtime.run.record, "
        "swarm_runtime.run.monitor, swarm_runtime.report, swarm_runtime.net.certs; "
        f"print(*sorted(set({modules!r}) & set(sys.modules)))"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert res.returncode == 0, res.stderr
    assert not res.stdout.strip(), f"imported, though the agent image lacks them: {res.stdout}"


def test_test_extras_are_not_used_by_the_package() -> None:
    """What the image leaves out as test tooling is declared, and no package module imports
    it, not even as an optional (guarded) import: such an extra would be a runtime one."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    extras = project.get("optional-dependencies", {})
    undeclared = TEST_EXTRAS - set(extras)
    assert not undeclared, f"test extras {sorted(undeclared)} are not in pyproject.toml"
    modules_of: dict[str, set[str]] = {}
    for module, dists in importlib.metadata.packages_distributions().items():
        for dist in dists:
            modules_of.setdefault(_norm(dist), set()).add(module)
    imported = _third_party_imports(guarded=True)
    used = []
    for extra in sorted(TEST_EXTRAS):
        for spec in extras[extra]:
            dist = _norm(Requirement(spec).name)
            for module in sorted(modules_of.get(dist, {dist.replace("-", "_")})):
                if module in imported:
                    used.append(f"  {extra}: {module} imported by {sorted(imported[module])}")
    assert not used, "test-only extras that the package imports:\n" + "\n".join(used)


def test_dockerfile_runtime_settings() -> None:
    state = _dockerfile_state()
    by_keyword: dict[str, list[str]] = {}
    for keyword, args in state.instructions:
        by_keyword.setdefault(keyword, []).append(args)
    # every stage starts from the build argument BASE: docker/build-base.sh's image where
    # no registry is reachable (docker build --build-arg BASE=...)
    assert set(state.bases) == {"${BASE}"}, f"FROM {state.bases}: use FROM ${{BASE}}"
    base = by_keyword["FROM"][0].split()[0]
    assert base.startswith("python:3.11"), f"base image {base} (the project targets 3.11)"
    users = by_keyword.get("USER", [])
    assert users, "no USER: the image would run as root"
    user = users[-1].split(":")[0]
    assert user not in ("root", "0"), f"USER {users[-1]} is root"
    health = by_keyword.get("HEALTHCHECK", [])
    assert health and not health[-1].upper().startswith("NONE"), "no HEALTHCHECK"
    assert json.loads(by_keyword["ENTRYPOINT"][-1]) == ["swarm"], "compose commands need it"
    version = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"][
        "version"
    ]
    labels = " ".join(by_keyword.get("LABEL", []))
    assert f'org.opencontainers.image.version="{version}"' in labels, (
        f"image version label is not the package version {version}"
    )


FIRST_PARTY = ("swarm_runtime", "agents", "estimator")  # [tool.setuptools.packages.find]


def _norm(dist: str) -> str:
    return re.sub(r"[-_.]+", "-", dist).lower()


def _guarded(node: ast.AST, parents: dict[ast.AST, ast.AST]) -> bool:
    """True inside ``try: ... except ImportError`` (an optional import)."""
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.Try):
            for handler in node.handlers:
                caught = ast.unparse(handler.type) if handler.type else "BaseException"
                if "ImportError" in caught or "ModuleNotFoundError" in caught:
                    return True
    return False


def _third_party_imports(guarded: bool = False) -> dict[str, set[str]]:
    """Top-level module name -> files of the package that import it (unguarded imports
    only, unless ``guarded``)."""
    found: dict[str, set[str]] = {}
    for pkg in FIRST_PARTY:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            parents = {c: n for n in ast.walk(tree) for c in ast.iter_child_nodes(n)}
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top in sys.stdlib_module_names or top in FIRST_PARTY:
                        continue
                    if guarded or not _guarded(node, parents):
                        found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def _image_distributions() -> set[str]:
    """Distributions the image gets: its pip installs (not those a build argument switches
    on), the package's dependencies and the extras it installs, and (from this
    environment's metadata) all of their dependencies."""
    state = _dockerfile_state()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    package = _package(state.installs)
    extras = package[2] if package else set()
    wanted = list(project.get("dependencies", []))
    for extra in sorted(extras):
        wanted += project.get("optional-dependencies", {}).get(extra, [])
    for inst in state.installs:
        if not inst.switch:
            wanted += [s for s in inst.specs if not PACKAGE_SPEC.match(s)]
    seen: set[str] = set()
    while wanted:
        req = Requirement(wanted.pop())
        name = _norm(req.name)
        if name in seen or (req.marker and not req.marker.evaluate({"extra": ""})):
            continue
        seen.add(name)
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            wanted += importlib.metadata.requires(req.name) or []
    return seen


def test_image_installs_every_imported_distribution() -> None:
    """The image installs the package non-editable from its declared dependencies only: a
    module imported without being declared (installed by hand here) is missing there."""
    image = _image_distributions() | _optional_distributions()  # optional: the test above
    to_dist = importlib.metadata.packages_distributions()
    missing = []
    for module, files in sorted(_third_party_imports().items()):
        if all(f.startswith(HOST_PACKAGES) for f in files):
            continue  # the host tools' own (HOST_EXTRAS): not in the image
        dists = to_dist.get(module)
        if not dists:
            missing.append(f"  {module} (imported by {sorted(files)}): not installed here either")
        elif not any(_norm(d) in image for d in dists):
            where = ", ".join(sorted(files))
            missing.append(f"  {module} (distribution {dists[0]}, imported by {where})")
    assert not missing, (
        "imported by the package but not in pyproject.toml's dependencies (nor installed by "
        "the Dockerfile), so absent from the image:\n" + "\n".join(missing)
    )


def test_only_the_host_tools_import_the_host_extras() -> None:
    """What HOST_EXTRAS bring is imported by the host tools alone (HOST_PACKAGES), so the
    image's processes (router, world, agents, recorder, monitor) never need it."""
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"][
        "optional-dependencies"
    ]
    host = {_norm(Requirement(s).name) for e in HOST_EXTRAS for s in extras[e]}
    to_dist = importlib.metadata.packages_distributions()
    for module, files in _third_party_imports(guarded=True).items():
        if any(_norm(d) in host for d in to_dist.get(module, [])):
            outside = sorted(f for f in files if not f.startswith(HOST_PACKAGES))
            assert not outside, f"{module} (a host extra) imported by {outside}"


# ---------------------------------------------------------------------- .dockerignore


def _ignored(patterns: list[str], path: str) -> bool:
    hit = False
    for pat in patterns:
        neg = pat.startswith("!")
        pat = pat.lstrip("!").strip("/")
        if fnmatch(path, pat) or fnmatch(path, pat.removeprefix("**/")):
            hit = not neg
    return hit


def test_dockerignore_of_the_build_context() -> None:
    lines = (ROOT / ".dockerignore").read_text(encoding="utf-8").splitlines()
    patterns = [ln.strip() for ln in lines if ln.strip() and not ln.startswith("#")]
    for path in (".venv", "runs", "results", ".git", "certs", "docker/certs", ".pytest_cache"):
        assert _ignored(patterns, path), f".dockerignore lets {path} into the build context"
    needed = ["pyproject.toml", "README.md", "scenarios", "swarm_runtime", "agents", "estimator"]
    for path in needed:
        assert not _ignored(patterns, path), f".dockerignore drops {path}, which the build needs"
