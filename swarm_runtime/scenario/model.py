"""The scenario: one swarm run's world, formation, sensors, estimator, network and faults."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, PlainSerializer, PlainValidator, WithJsonSchema, model_validator

from estimator.matching import MatcherSpec, parse_matcher_spec
from swarm_runtime.scenario.base import Model
from swarm_runtime.scenario.faults import FaultsConfig
from swarm_runtime.scenario.flight import (
    FormationConfig,
    SensorsConfig,
    TakeoffPose,
    TrajectoryConfig,
    WorldConfig,
)
from swarm_runtime.scenario.settings import (
    EstimatorSettings,
    InitMode,
    NetworkConfig,
    PgoSettings,
)
from swarm_runtime.wire import WireEncoding
from swarm_runtime.wire.fields import MAX_DRONES


def _matcher(value: Any) -> MatcherSpec:
    """A scenario's ``matcher``: the text is parsed once, here (estimator.matching)."""
    if isinstance(value, MatcherSpec):
        return value
    if not isinstance(value, str):
        raise ValueError("matcher must be a string: 'none', 'simple@T' or 'learned'")
    return parse_matcher_spec(value)


Matcher = Annotated[
    MatcherSpec,
    PlainValidator(_matcher),
    PlainSerializer(str, return_type=str),
    WithJsonSchema({"type": "string"}),
]


MAX_DURATION_S = 3600.0  # [s] one scenario is at most an hour of flight
MAX_FRAMES = 100_000  # frames of one run (duration x rate)
MAX_MEMORY_BYTES = 4 << 30  # what a run's per-frame tables may take (memory_estimate)


class Scenario(Model):
    """One swarm run: world, formation, sensors, estimator, network and faults.

    takeoff: the take-off plan the agents are given, one pose per drone; empty: the
    formation's poses at t = 0 (:func:`swarm_runtime.scenario.formation.takeoff_poses`).
    """

    name: str = Field(default="scenario", pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    duration_s: Annotated[float, Field(gt=0.0, le=MAX_DURATION_S)] = 20.0
    rate_hz: Annotated[float, Field(gt=0.0, le=100.0)] = 10.0
    mode: Literal["lockstep", "realtime"] = "lockstep"
    matcher: Matcher = parse_matcher_spec("simple@0.99")
    world: WorldConfig = WorldConfig()
    formation: FormationConfig = FormationConfig()
    trajectory: TrajectoryConfig = TrajectoryConfig()
    takeoff: tuple[TakeoffPose, ...] = ()
    sensors: SensorsConfig = SensorsConfig()
    pgo: PgoSettings = PgoSettings()
    estimator: EstimatorSettings = EstimatorSettings()
    network: NetworkConfig = NetworkConfig()
    faults: FaultsConfig = FaultsConfig()

    @model_validator(mode="after")
    def _ids_in_range(self) -> Scenario:
        n, f = self.formation.drones, self.faults
        ids = [i for o in f.link_loss for i in (o.src, o.dst)]
        ids += [i for o in f.link_delay for i in (o.src, o.dst)]
        ids += [d for c in f.camera_blackouts for d in c.drones]
        ids += [d for p in f.partitions for g in p.groups for d in g]
        ids += [c.drone for c in f.crashes] + [j.drone for j in f.late_joins]
        bad = sorted({i for i in ids if i >= n})
        if bad:
            raise ValueError(f"faults name drones {bad}, but the formation has drones 0..{n - 1}")
        k = self.estimator.max_neighbours
        if k is not None and k < n - 1 and self.estimator.init is not InitMode.PLAN:
            raise ValueError(
                f"estimator.max_neighbours {k} < {n - 1} needs estimator.init plan (a "
                f"neighbourhood's first members come from the take-off plan), not "
                f"{self.estimator.init}; give max_neighbours: null or init: plan"
            )
        if self.takeoff and len(self.takeoff) != n:
            raise ValueError(f"takeoff has {len(self.takeoff)} poses; give one per drone ({n})")
        if n > MAX_DRONES and self.network.encoding is WireEncoding.COMPACT:
            raise ValueError(
                f"network.encoding compact carries at most {MAX_DRONES} drones (its id masks "
                f"are 64-bit), the formation has {n}: give network.encoding float32"
            )
        if self.n_frames > MAX_FRAMES:
            raise ValueError(
                f"duration_s x rate_hz is {self.n_frames} frames, more than {MAX_FRAMES}: "
                "shorten duration_s or lower rate_hz"
            )
        if self.memory_estimate() > MAX_MEMORY_BYTES:
            raise ValueError(
                f"{n} drones over {self.n_frames} frames need about "
                f"{self.memory_estimate() / 2**30:.1f} GiB of per-frame tables (the world's "
                f"poses, the recorder's truth), more than {MAX_MEMORY_BYTES >> 30} GiB: "
                "shorten duration_s, lower rate_hz or fly fewer drones"
            )
        return self

    def memory_estimate(self) -> int:
        """Bytes of the run's per-frame tables: the simulator's poses (F x N 4 x 4) and
        the recorder's true relative positions (F x N x N x 3), float64."""
        f, n = self.n_frames, self.n_drones
        return 8 * f * n * (16 + 3 * n)

    @property
    def n_drones(self) -> int:
        return self.formation.drones

    @property
    def n_frames(self) -> int:
        return max(1, int(round(self.duration_s * self.rate_hz)))

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz
