"""Scenario files: typed, closed, validated configuration of one swarm run.

A scenario is a YAML file validated by the pydantic models below (``extra="forbid"``,
frozen). It is loaded once at the edge (CLI) and passed down; nothing else reads files.
Every physical quantity names its unit in the field name or its description.

Errors are raised as :class:`ScenarioError`, whose message names the file, the field and
what is expected; the CLI turns it into exit status 2 without a traceback.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from swarm_runtime.errors import ScenarioError
from swarm_runtime.wire.messages import WireEncoding

Probability = Annotated[float, Field(ge=0.0, le=1.0)]
PositiveFloat = Annotated[float, Field(gt=0.0)]
NonNegFloat = Annotated[float, Field(ge=0.0)]

MATCHER_PATTERN = re.compile(r"^(none|learned|simple@(0?\.\d*[1-9]\d*))$")  # 0 < T < 1


class _Model(BaseModel):
    # allow_inf_nan=False: every number must be finite (an infinite duration has no frame
    # count); the one exception is huber_delta, where inf disables the robust loss.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Cylinder(_Model):
    """A vertical cylinder obstacle (tree trunk) from the ground up to ``height_m``."""

    x_m: float
    y_m: float
    radius_m: PositiveFloat
    height_m: PositiveFloat = 20.0


class ForestConfig(_Model):
    """Random trees (vertical cylinders) drawn uniformly in the area from the seed."""

    count: Annotated[int, Field(ge=0, le=5000)] = 0
    radius_m: tuple[PositiveFloat, PositiveFloat] = (0.15, 0.4)
    clearance_m: NonNegFloat = Field(
        default=1.0, description="no tree centre closer than this to any drone's path [m]"
    )

    @field_validator("radius_m")
    @classmethod
    def _ordered(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError("radius_m must be [min, max] with min <= max")
        return v


class WorldConfig(_Model):
    """The simulated environment; world frame W: x forward along the path, z up."""

    area_m: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = (70.0, 30.0, 3.0)
    forest: ForestConfig = ForestConfig()
    obstacles: tuple[Cylinder, ...] = ()


class FormationConfig(_Model):
    """A circular formation of ``drones`` drones whose centre follows the trajectory.

    Drone k sits at angle 2*pi*k/N + spin*t on a horizontal circle of ``radius_m``, at
    altitude ``altitude_m`` + ``altitude_spread_m`` * sin(2*pi*k/N + phase). Each drone's
    yaw is the path heading plus a wobble of ``yaw_wobble_deg`` amplitude at
    ``yaw_wobble_hz`` with a per-drone phase, so which neighbours are visible changes.
    """

    drones: Annotated[int, Field(ge=1, le=64)] = 5
    radius_m: PositiveFloat = 4.0
    altitude_m: PositiveFloat = 1.5
    altitude_spread_m: NonNegFloat = 0.5
    spin_rad_s: float = 0.1
    yaw_wobble_deg: Annotated[float, Field(ge=0.0, le=180.0)] = 20.0
    yaw_wobble_hz: NonNegFloat = 0.1
    facing: Literal["path", "centre"] = Field(
        default="centre",
        description=(
            "base yaw: toward the formation centre (teammates in the 180-degree camera's "
            "view, as in relative-localization formation flights) or along the path heading"
        ),
    )


class TrajectoryConfig(_Model):
    """Path of the formation centre: a straight line along +x with a lateral sine."""

    start_m: tuple[float, float] = (-26.0, 0.0)
    length_m: NonNegFloat = 52.0
    lateral_amplitude_m: NonNegFloat = 2.0
    lateral_period_s: PositiveFloat = 15.0


class CameraConfig(_Model):
    """Fisheye camera looking along the body +x axis; detections are bearings."""

    fov_deg: Annotated[float, Field(gt=0.0, le=360.0)] = 180.0
    range_m: PositiveFloat = 15.0
    bearing_noise: NonNegFloat = Field(
        default=0.0035,
        description="std of the noise added per unit-vector component, then renormalised",
    )
    miss_prob: Probability = 0.05
    fake_prob: Probability = Field(
        default=0.1, description="probability that an empty slot holds a fake"
    )
    slots: Annotated[int, Field(ge=0, le=256)] = 8


class LedConfig(_Model):
    """IR LEDs of the observed drone, emitting in a cone around its body -x axis."""

    cone_half_angle_deg: Annotated[float, Field(gt=0.0, le=180.0)] = 150.0


class UwbConfig(_Model):
    """Ultra-wideband ranges between every pair of drones (they carry IDs)."""

    noise_m: NonNegFloat = 0.05
    dropout: Probability = 0.02
    max_range_m: PositiveFloat = 30.0
    nlos_bias_m: NonNegFloat = Field(
        default=0.2, description="mean positive bias when the line is blocked"
    )


class PvoConfig(_Model):
    """Pseudo visual odometry: true increment per frame plus noise (per axis)."""

    trans_noise_m: NonNegFloat = 0.1
    rot_noise_deg: NonNegFloat = 1.0


class SensorsConfig(_Model):
    camera: CameraConfig = CameraConfig()
    led: LedConfig = LedConfig()
    uwb: UwbConfig = UwbConfig()
    pvo: PvoConfig = PvoConfig()


class PgoSettings(_Model):
    """Pose-graph back-end settings (the scipy least-squares solver in each agent)."""

    enabled: bool = True
    huber_delta: Annotated[PositiveFloat, Field(allow_inf_nan=True)] = Field(
        default=2.0, description="robust-loss threshold [sigma]; .inf disables the robust loss"
    )
    huber_curvature: Annotated[float, Field(ge=0.0, lt=1.0)] = Field(
        default=0.9,
        description=(
            "fraction of Huber's second derivative in the solver's step model; 0 gives "
            "IRLS steps (docs/performance.md: 0.9 converges in fewer evaluations and closer "
            "to the minimum)"
        ),
    )
    max_nfev: Annotated[int, Field(ge=1, le=1000)] = 20
    realtime_max_nfev: Annotated[int, Field(ge=1, le=1000)] | None = Field(
        default=3,
        description=(
            "realtime mode: at most this many scipy evaluations per PGO (after the warm "
            "steps), and never more than max_nfev; null: max_nfev. A realtime agent runs "
            "its PGO on a fraction of the frames, so each solve starts farther from its "
            "minimum (measured at 16 drones: 8-16 evaluations, against 2 with the PGO on "
            "every frame); capped, the next solve goes on from the estimate. Offline "
            "forest-16 with the PGO every 4th frame: RPE 0.525 m capped at 3, 0.505 m "
            "uncapped (docs/performance.md)"
        ),
    )
    period_frames: Annotated[int, Field(ge=1, le=50)] = Field(
        default=1,
        description=(
            "run the PGO every this many frames, drone i on the frames f with "
            "(f + i) % period_frames == 0 (staggered); the other frames end with the Kalman "
            "update of the frame's own matches and ranges. 1: every frame"
        ),
    )
    warm_steps: Annotated[int, Field(ge=0, le=20)] = Field(
        default=3,
        description=(
            "robust Gauss-Newton steps before least_squares, each kept if it lowers the "
            "cost; 0 starts at the prior (docs/performance.md: 3 saves scipy 1.7 of its "
            "4.7 evaluations on 16-drone graphs, as close to the minimum)"
        ),
    )
    tolerance: Annotated[float, Field(gt=0.0, lt=1.0)] = Field(
        default=1e-3,
        description=(
            "scipy least_squares ftol = xtol = gtol. Measured on 4-32 drone graphs with "
            "huber_curvature 0.9: solutions within 0.07 posterior sigmas of the converged "
            "minimum up to 16 drones (0.32 at 32), closer than 1e-4 with IRLS steps "
            "(docs/performance.md)"
        ),
    )
    range_sigma_m: PositiveFloat | None = Field(
        default=0.15,
        description=(
            "UWB range std the estimator assumes [m]; null: sensors.uwb.noise_m. 0.15 is "
            "calibrated: against the simulator's truth the range error RMS is 0.17-0.20 m "
            "in the forest and NLOS scenes (blocked lines are biased) and 0.05 m in LOS "
            "(docs/results.md)"
        ),
    )
    share_inflation: Annotated[float, Field(ge=1.0)] = Field(
        default=1.0,
        description="variance factor on neighbours' shared same-frame observations [-]",
    )
    prior_inflation: Annotated[float, Field(ge=1.0)] = Field(
        default=1.0, description="variance factor on the propagated priors in the PGO [-]"
    )
    observation_var_scale: Annotated[float, Field(gt=0.0)] | None = Field(
        default=None,
        description=(
            "factor on the matcher's variances (own detections and neighbours' shared "
            "observations) in the PGO [-]. Default: 0.03 for Simple Match, whose (1 - cos) * "
            "100 variance (about 0.1 m^2 at cos 0.999) is some 30 x the measured error of a "
            "matched range x bearing (about 0.003 m^2 per axis); 1 otherwise"
        ),
    )
    joint_prior: bool = Field(
        default=True,
        description=(
            "keep the neighbours' joint covariance between frames (the PGO correlates "
            "them) and use it as one joint prior, instead of each neighbour's block alone"
        ),
    )
    ego: bool = Field(
        default=True,
        description="estimate the drone's own odometry error per frame as one shared variable",
    )
    use_shares: bool = True
    use_ranges: bool = True
    use_pair_ranges: bool = Field(
        default=False,
        description=(
            "the neighbours' own UWB ranges (between each other and to us) as pair-range "
            "factors. Off by default: measured, they made every shipped scene less accurate "
            "and the 16-drone solve 1.5 x slower (docs/performance.md)"
        ),
    )
    solver: Literal["preconditioned", "exact"] = Field(
        default="preconditioned",
        description=(
            "least_squares in whitened coordinates with LSMR steps (preconditioned), or with "
            "the SVD trust-region solver (exact); same factors and minimum"
        ),
    )


class EstimatorSettings(_Model):
    """Agent-side filter settings around the matcher and the PGO."""

    init_noise_m: NonNegFloat = Field(
        default=0.1, description="noise of the take-off plan the agents start from [m per axis]"
    )
    stale_after_frames: Annotated[int, Field(ge=1)] = 10
    learned_weights: str | None = Field(
        default=None,
        description="weights file (.npz from swarm train) of matcher learned; default: shipped",
    )

    @field_validator("learned_weights")
    @classmethod
    def _weights_exist(cls, v: str | None) -> str | None:
        if v is not None and not Path(v).is_file():
            raise ValueError(f"no such weights file {v!r} (give the learned-v1.npz of swarm train)")
        return v


class NetworkConfig(_Model):
    """Zenoh topology. ``router``: the launcher hosts a router session on loopback and
    every process is a client. ``peer``: every process is a peer listening on its own
    loopback port and connecting to all the others (explicit endpoints, no scouting)."""

    mode: Literal["router", "peer"] = "router"
    router_endpoint: str | None = Field(
        default=None, description="connect to this router instead of starting one (tcp/HOST:PORT)"
    )
    router_listen: str | None = Field(
        default=None,
        description="listen endpoint of the router `swarm run` hosts; default a free loopback port",
    )
    run_id: str | None = Field(
        default=None, description="key namespace of the run; default: random"
    )
    lockstep_timeout_s: PositiveFloat = 10.0
    start_timeout_s: PositiveFloat = 60.0
    pin_agents: Literal["auto", "always", "never"] = Field(
        default="auto",
        description=(
            "swarm run pins each agent process to one CPU, round-robin over its own: "
            "always, never, or auto = when there are at most 8 agents per CPU (measured on "
            "2 cores: less CPU and fewer late frames up to 16 drones, more lag at 32; "
            "docs/performance.md). Agents started by hand or by docker/ are not pinned"
        ),
    )
    realtime_skip_pgo: bool = Field(
        default=True,
        description=(
            "realtime: an agent runs its PGO only on its turns (every stride-th frame, "
            "staggered by drone id, the stride widened after a late frame and narrowed "
            "after a PGO in time; agents/pacing.py), and skips it on a turn when its next "
            "frame's sensors already came or its PGO would end past 80% of the period; "
            "such frames end with the Kalman update and count as pgo_skipped. Lockstep "
            "never skips"
        ),
    )
    encoding: WireEncoding = Field(
        default=WireEncoding.COMPACT,
        description=(
            "wire encoding of the agent-to-agent messages (pvo, poses, state): compact "
            "(quantized, only what receivers use; docs/architecture.md), float32, or float64 "
            "(the reference)"
        ),
    )


class LinkLossOverride(_Model):
    """Loss probability of one directed link ``src -> dst`` (optionally one topic)."""

    src: Annotated[int, Field(ge=0, le=63)]
    dst: Annotated[int, Field(ge=0, le=63)]
    packet_loss: Probability
    topic: Literal["pvo", "poses"] | None = None


class BurstLoss(_Model):
    """Gilbert-Elliott bursty loss per directed link: a good and a bad state, each with
    its own loss rate, and per-message transition probabilities between them."""

    p_good_to_bad: Probability = 0.05
    p_bad_to_good: Probability = 0.3
    loss_good: Probability = 0.0
    loss_bad: Probability = 0.8


class TimeWindow(_Model):
    """A closed interval of simulated time [s]."""

    start_s: NonNegFloat
    end_s: NonNegFloat

    @model_validator(mode="after")
    def _ordered(self) -> TimeWindow:
        if self.end_s < self.start_s:
            raise ValueError("end_s must be >= start_s")
        return self


class Partition(TimeWindow):
    """During the window, drones in different groups cannot hear each other."""

    groups: tuple[tuple[Annotated[int, Field(ge=0, le=63)], ...], ...]


class CameraBlackout(TimeWindow):
    """During the window the listed drones' cameras see nothing (an occlusion burst)."""

    drones: tuple[Annotated[int, Field(ge=0, le=63)], ...]


class FakeBurst(TimeWindow):
    """During the window every empty camera slot holds a fake with this probability."""

    fake_prob: Probability


class UwbFault(TimeWindow):
    """During the window UWB ranges drop out and/or carry this NLOS bias."""

    dropout: Probability = 0.0
    nlos_bias_m: NonNegFloat = 0.0


class Crash(_Model):
    """SIGKILL of drone ``drone``'s agent at ``at_s``; restarted after ``restart_after_s``."""

    drone: Annotated[int, Field(ge=0, le=63)]
    at_s: NonNegFloat
    restart_after_s: NonNegFloat | None = None


class LateJoin(_Model):
    """Drone ``drone``'s agent starts only at ``at_s`` (the drone flies from the start)."""

    drone: Annotated[int, Field(ge=0, le=63)]
    at_s: NonNegFloat


class FaultsConfig(_Model):
    """Injected faults, all drawn from the scenario seed (reproducible)."""

    packet_loss: Probability = Field(
        default=0.0, description="probability that a message on a directed agent link is lost"
    )
    topic_loss: dict[Literal["pvo", "poses"], Probability] = Field(
        default_factory=dict, description="per-topic loss probability (replaces packet_loss)"
    )
    link_loss: tuple[LinkLossOverride, ...] = ()
    burst: BurstLoss | None = None
    partitions: tuple[Partition, ...] = ()
    camera_blackouts: tuple[CameraBlackout, ...] = ()
    fake_bursts: tuple[FakeBurst, ...] = ()
    uwb_faults: tuple[UwbFault, ...] = ()
    crashes: tuple[Crash, ...] = ()
    late_joins: tuple[LateJoin, ...] = ()
    restart_on_failure: bool = Field(
        default=False, description="restart an agent that dies unplanned (the run goes on)"
    )


class Scenario(_Model):
    """One swarm run: world, formation, sensors, estimator, network and faults."""

    name: str = Field(default="scenario", pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    duration_s: PositiveFloat = 20.0
    rate_hz: Annotated[float, Field(gt=0.0, le=100.0)] = 10.0
    mode: Literal["lockstep", "realtime"] = "lockstep"
    matcher: str = "simple@0.99"
    world: WorldConfig = WorldConfig()
    formation: FormationConfig = FormationConfig()
    trajectory: TrajectoryConfig = TrajectoryConfig()
    sensors: SensorsConfig = SensorsConfig()
    pgo: PgoSettings = PgoSettings()
    estimator: EstimatorSettings = EstimatorSettings()
    network: NetworkConfig = NetworkConfig()
    faults: FaultsConfig = FaultsConfig()

    @field_validator("matcher")
    @classmethod
    def _matcher(cls, v: str) -> str:
        if not MATCHER_PATTERN.fullmatch(v):  # fullmatch: "$" alone accepts a trailing "\n"
            raise ValueError("matcher must be 'none', 'simple@T' with 0 < T < 1, or 'learned'")
        return v

    @model_validator(mode="after")
    def _fault_ids_in_range(self) -> Scenario:
        n, f = self.formation.drones, self.faults
        ids = [i for o in f.link_loss for i in (o.src, o.dst)]
        ids += [d for c in f.camera_blackouts for d in c.drones]
        ids += [d for p in f.partitions for g in p.groups for d in g]
        ids += [c.drone for c in f.crashes] + [j.drone for j in f.late_joins]
        bad = sorted({i for i in ids if i >= n})
        if bad:
            raise ValueError(f"faults name drones {bad}, but the formation has drones 0..{n - 1}")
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


def _format_validation(path: str, err: ValidationError) -> str:
    """One line for one problem; a summary line and one line per problem otherwise."""
    items = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (check the spelling; see docs/scenarios.md for the schema)"
        got = e.get("input")
        got_s = "" if e["type"] == "missing" or isinstance(got, dict) else f" (got {got!r})"
        items.append(f"{loc}: {msg}{got_s}")
    if len(items) == 1:
        return f"{path}: invalid scenario: {items[0]}"
    lines = [f"{path}: invalid scenario ({len(items)} problems)"]
    return "\n".join(lines + [f"  - {item}" for item in items])


def parse_scalar(text: str) -> Any:
    """Parse a ``--set`` value as YAML (``7`` -> int, ``0.3`` -> float, ``[1, 2]`` -> list)."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def apply_overrides(data: dict[str, Any], overrides: list[str], origin: str) -> dict[str, Any]:
    """Apply ``a.b=value`` overrides to a raw scenario mapping (before validation)."""
    out: dict[str, Any] = dict(data)
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError(f"{origin}: --set {item!r}: expected KEY=VALUE, e.g. seed=7")
        parts = key.strip().split(".")
        node = out
        for p in parts[:-1]:
            child = node.get(p)
            child = dict(child) if isinstance(child, dict) else {}
            node[p] = child
            node = child
        node[parts[-1]] = parse_scalar(value)
    return out


def scenario_from_dict(data: Any, origin: str = "<scenario>") -> Scenario:
    """Validate a raw mapping into a :class:`Scenario` or raise :class:`ScenarioError`."""
    if not isinstance(data, dict):
        kind = "empty" if data is None else f"a {type(data).__name__}"
        raise ScenarioError(f"{origin}: a scenario must be a YAML mapping of keys, got {kind}")
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format_validation(origin, err)) from None


def read_scenario_yaml(path: str | Path) -> dict[str, Any]:
    """Read a scenario file into a raw mapping; errors name the file and the line."""
    p = Path(path)
    if not p.is_file():
        raise ScenarioError(f"{p}: no such scenario file (give a path to a .yaml file)")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ScenarioError(f"{p}: not valid YAML{where}: {problem}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{p}: not a UTF-8 text file") from None
    if not isinstance(data, dict):
        kind = "empty" if data is None else f"a {type(data).__name__}"
        raise ScenarioError(f"{p}: a scenario must be a YAML mapping of keys, got {kind}")
    return data


def load_scenario(path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Load, override (``a.b=value``) and validate a scenario file."""
    data = read_scenario_yaml(path)
    origin = str(path)
    if overrides:
        data = apply_overrides(data, overrides, origin)
        origin = f"{path} (with --set {' '.join(overrides)})"
    return scenario_from_dict(data, origin)


def dump_scenario(scenario: Scenario) -> str:
    """The fully resolved scenario as YAML (every default written out)."""
    return yaml.safe_dump(scenario.model_dump(mode="json"), sort_keys=False)
