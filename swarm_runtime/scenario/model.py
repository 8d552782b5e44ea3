"""The scenario: one swarm run's world, formation, sensors, estimator, network and faults."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, PlainSerializer, PlainValidator, WithJsonSchema, model_validator

from estimator.matching import MatcherSpec, parse_matcher_spec
from swarm_runtime.scenario.base import Model, PositiveFloat
from swarm_runtime.scenario.faults import FaultsConfig
from swarm_runtime.scenario.flight import (
    FormationConfig,
    SensorsConfig,
    TakeoffPose,
    TrajectoryConfig,
    WorldConfig,
)
from swarm_runtime.scenario.settings import EstimatorSettings, NetworkConfig, PgoSettings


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


class Scenario(Model):
    """One swarm run: world, formation, sensors, estimator, network and faults.

    takeoff: the take-off plan the agents are given, one pose per drone; empty: the
    formation's poses at t = 0 (:func:`swarm_runtime.scenario.formation.takeoff_poses`).
    """

    name: str = Field(default="scenario", pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    duration_s: PositiveFloat = 20.0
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
        ids += [d for c in f.camera_blackouts for d in c.drones]
        ids += [d for p in f.partitions for g in p.groups for d in g]
        ids += [c.drone for c in f.crashes] + [j.drone for j in f.late_joins]
        bad = sorted({i for i in ids if i >= n})
        if bad:
            raise ValueError(f"faults name drones {bad}, but the formation has drones 0..{n - 1}")
        if self.takeoff and len(self.takeoff) != n:
            raise ValueError(f"takeoff has {len(self.takeoff)} poses; give one per drone ({n})")
        return self

    @property
    def n_drones(self) -> int:
        return self.formation.drones

    @property
    def n_frames(self) -> int:
        return max(1, int(round(self.duration_s * self.rate_hz)))

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz
