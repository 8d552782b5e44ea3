"""Pose graphs recorded from lockstep swarm runs, kept as a small .npz fixture.

The graphs are the ones the agents really solve: the in-process swarm
(:class:`agents.lockstep.LockstepSwarm`, the offline run's driver) flies a scenario and
every PGO call is seen on its way to the solver; a few (frame, drone) pairs are kept with
their :class:`~estimator.pgo.PgoConfig`. Regenerate the fixture (about two minutes, most
of it the 32-drone flight) with

    .venv/bin/python -m tests.estimator.recorded_graphs

The archive is one flat .npz: per graph ``g<k>/<field>`` for the graph's arrays,
``g<k>/f<b>/<field>`` for its factor blocks (``g<k>/f<b>/kind`` the class name) and
``g<k>/config`` the solver settings as JSON.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

import estimator.local as local
import estimator.pgo as pgo
from estimator.pgo import FactorBlock, PgoConfig, PoseGraph, SolveResult

FIXTURE = Path(__file__).parent / "data" / "pgo_graphs.npz"
SCENARIOS = Path(__file__).parents[2] / "scenarios"

# (label, scenario file, matcher, --set overrides): 4, 8, 16 and 32 drones
RUNS: tuple[tuple[str, str, str, list[str]], ...] = (
    ("demo-4", "demo.yaml", "simple@0.99", ["formation.drones=4"]),
    ("forest-8", "forest-8.yaml", "learned", []),
    ("forest-16", "forest-16.yaml", "learned", []),
    (
        "forest-32",
        "forest-16.yaml",
        "learned",
        ["formation.drones=32", "formation.radius_m=9", "sensors.camera.slots=36"],
    ),
)
FRAMES = (4, 20, 44)  # the frames whose graphs are kept (the first few start from take-off)
SECONDS = 4.5  # each flight's length: frames 0-44 at 10 Hz
SYMMETRIC = ("prior_cov_joint",)  # saved as their upper triangle (32 drones: 139 kB each)

Recorded = list[tuple[str, PoseGraph, PgoConfig]]  # (label, graph, its solver settings)
"""label: the run's, the frame's and the drone's, e.g. "forest-16 f20 d8"."""


def record(label: str, file: str, matcher: str, overrides: list[str]) -> Recorded:
    """The graphs of drones 0 and n // 2 (drone 0 alone above 16 drones: the fixture stays
    small) at :data:`FRAMES` of one lockstep flight."""
    from agents.core import AgentCore
    from agents.lockstep import LockstepSwarm
    from swarm_runtime.scenario.loading import load_scenario
    from swarm_runtime.world.feed import world_feed

    sets = [*overrides, f"matcher={matcher}", f"duration_s={SECONDS}"]
    scenario = load_scenario(SCENARIOS / file, sets)
    n = scenario.n_drones
    drones = (0, n // 2) if n <= 16 else (0,)
    swarm = LockstepSwarm([AgentCore(scenario, i) for i in range(n)], "record")
    frame_calls: list[tuple[PoseGraph, PgoConfig]] = []
    solve = local.solve

    def spy(graph: PoseGraph, config: PgoConfig) -> SolveResult:
        frame_calls.append((graph, config))
        return solve(graph, config)

    out: Recorded = []
    local.solve = spy
    try:
        for f, ff in enumerate(world_feed(scenario)):
            frame_calls.clear()
            swarm.frame(ff.sensors)  # the cores finish in drone order, one PGO each
            if f in FRAMES and len(frame_calls) == n:
                out += [(f"{label} f{f} d{i}", *frame_calls[i]) for i in drones]
    finally:
        local.solve = solve
    return out


def save(path: Path, graphs: Recorded) -> None:
    """Write the graphs to ``path`` (.npz, see the module docstring)."""
    arrays: dict[str, np.ndarray] = {}
    for k, (label, g, config) in enumerate(graphs):
        meta = {"label": label, "config": dataclasses.asdict(config)}
        arrays[f"g{k}/meta"] = np.array(json.dumps(meta))
        for name, value in _fields(g):
            if value is not None and name in SYMMETRIC:
                square = np.asarray(value)
                arrays[f"g{k}/{name}"] = square[np.triu_indices(len(square))]
            elif value is not None:
                arrays[f"g{k}/{name}"] = np.asarray(value)
        for b, block in enumerate(g.factors):
            arrays[f"g{k}/f{b}/kind"] = np.array(type(block).__name__)
            for name, value in _fields(block):
                arrays[f"g{k}/f{b}/{name}"] = np.asarray(value)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


def load(path: Path = FIXTURE) -> Recorded:
    """The graphs :func:`save` wrote, in their order."""
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    out: Recorded = []
    for k in range(sum(1 for key in data if key.endswith("/meta"))):
        meta = json.loads(str(data[f"g{k}/meta"]))
        fields = _under(data, f"g{k}/")
        blocks = []
        for b in range(sum(1 for key in fields if key.endswith("/kind"))):
            block_fields = _under(fields, f"f{b}/")
            kind: type[FactorBlock] = getattr(pgo, str(block_fields.pop("kind")))
            blocks.append(kind(**block_fields))
        arrays = {k: _symmetric(v) if k in SYMMETRIC else v for k, v in fields.items()}
        g = PoseGraph(**{k: v for k, v in arrays.items() if "/" not in k}, factors=tuple(blocks))
        out.append((meta["label"], g, PgoConfig(**meta["config"])))
    return out


def _fields(obj: object) -> Iterator[tuple[str, object]]:
    """A dataclass's array fields (name, value); the factors are saved on their own."""
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        if f.name != "factors":
            yield f.name, getattr(obj, f.name)


def _symmetric(triu: np.ndarray) -> np.ndarray:
    """The symmetric (n, n) matrix of its upper triangle, n (n + 1) / 2 values row by row."""
    n = int(round((np.sqrt(8 * triu.size + 1) - 1) / 2))
    out = np.zeros((n, n))
    out[np.triu_indices(n)] = triu
    return out + np.triu(out, 1).T


def _under(data: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    """The entries under ``prefix``, the prefix taken off; the graph's meta left out."""
    n = len(prefix)
    return {k[n:]: v for k, v in data.items() if k.startswith(prefix) and k != prefix + "meta"}


def main() -> None:
    from swarm_runtime.process import tune_allocator

    tune_allocator()  # as the agents run
    graphs = [g for run in RUNS for g in record(*run)]
    save(FIXTURE, graphs)
    sizes = {label.split()[0]: g.n_vars + 1 for label, g, _ in graphs}
    print(f"{FIXTURE}: {len(graphs)} graphs ({sizes}), {FIXTURE.stat().st_size} bytes")


if __name__ == "__main__":
    main()
