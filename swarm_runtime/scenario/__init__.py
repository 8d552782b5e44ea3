"""Scenario files: typed, closed, validated configuration of one swarm run.

A scenario is a YAML file validated by pydantic models (``extra="forbid"``, frozen): the
flight (:mod:`.flight`: world, formation, path, take-off plan, sensors), the estimator and
network settings (:mod:`.settings`), the injected faults (:mod:`.faults`) and the whole
(:mod:`.model`). It is loaded once at the edge (CLI, :mod:`.loading`) and passed down;
nothing else reads files. Every physical quantity names its unit in the field name or
its description. :mod:`.formation` turns the formation into poses.

Errors are raised as :class:`ScenarioError`, whose message names the file, the field and
what is expected; the CLI turns it into exit status 2 without a traceback.
"""

from swarm_runtime.errors import ScenarioError
from swarm_runtime.scenario.faults import (
    BurstLoss,
    CameraBlackout,
    Crash,
    DelayModel,
    FakeBurst,
    FaultsConfig,
    LateJoin,
    LinkDelayOverride,
    LinkLossOverride,
    Partition,
    RateCap,
    TimeWindow,
    UwbFault,
)
from swarm_runtime.scenario.flight import (
    CameraConfig,
    Cylinder,
    ForestConfig,
    FormationConfig,
    LedConfig,
    PvoConfig,
    SensorsConfig,
    TakeoffPose,
    TrajectoryConfig,
    UwbConfig,
    WorldConfig,
)
from swarm_runtime.scenario.loading import (
    apply_overrides,
    dump_scenario,
    load_scenario,
    parse_scalar,
    read_scenario_yaml,
    scenario_from_dict,
)
from swarm_runtime.scenario.model import Scenario
from swarm_runtime.scenario.settings import EstimatorSettings, NetworkConfig, PgoSettings

__all__ = [
    "BurstLoss",
    "CameraBlackout",
    "CameraConfig",
    "Crash",
    "DelayModel",
    "Cylinder",
    "EstimatorSettings",
    "FakeBurst",
    "FaultsConfig",
    "ForestConfig",
    "FormationConfig",
    "LateJoin",
    "LinkDelayOverride",
    "LedConfig",
    "LinkLossOverride",
    "NetworkConfig",
    "Partition",
    "PgoSettings",
    "PvoConfig",
    "RateCap",
    "Scenario",
    "ScenarioError",
    "SensorsConfig",
    "TakeoffPose",
    "TimeWindow",
    "TrajectoryConfig",
    "UwbConfig",
    "UwbFault",
    "WorldConfig",
    "apply_overrides",
    "dump_scenario",
    "load_scenario",
    "parse_scalar",
    "read_scenario_yaml",
    "scenario_from_dict",
]
