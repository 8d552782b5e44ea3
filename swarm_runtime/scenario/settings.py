"""How the agents estimate and talk: the PGO, the estimator around it, the network."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator

from swarm_runtime.scenario.base import Model, NonNegFloat, PositiveFloat, Probability
from swarm_runtime.wire import WireEncoding


class PgoSettings(Model):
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
    solver: Literal["preconditioned", "exact", "gauss-newton"] = Field(
        default="gauss-newton",
        description=(
            "robust Gauss-Newton with Levenberg-Marquardt damping on dense normal equations "
            "(gauss-newton, scipy.linalg, 1.4-2.5 x faster), or least_squares in whitened "
            "coordinates with LSMR steps (preconditioned), or with the SVD trust-region "
            "solver (exact); same factors and minimum (tests/estimator/test_gauss_newton.py)"
        ),
    )


class InitMode(StrEnum):
    """Where an agent's view of its neighbours starts (docs/scenarios.md, cold start)."""

    PLAN = "plan"  # the take-off plan with init_noise_m: every neighbour localized at once
    COARSE = "coarse"  # the plan off by coarse_position_m and coarse_yaw_deg (seeded)
    UNKNOWN = "unknown"  # no prior at all


class ColdStartSettings(Model):
    """The cold start (estimator.init coarse or unknown, estimator/coldstart/): a neighbour
    is initializing, left out of the matcher and the PGO, until ``min_votes`` frames of a
    ``window_s`` window agree on its pose (from the ranges, the anonymous bearings the
    drones share while any of them initializes, and both drones' odometry)."""

    window_s: Annotated[float, Field(gt=0.0, le=10.0)] = 1.5
    min_votes: Annotated[int, Field(ge=2, le=100)] = 4
    range_max_age_s: Annotated[float, Field(gt=0.0, le=10.0)] = Field(
        default=1.5,
        description=(
            "a pair's last UWB range is used this long [s] (ranges come when they come: "
            "about 1 Hz per pair in MILUV)"
        ),
    )


class EstimatorSettings(Model):
    """Agent-side filter settings around the matcher and the PGO."""

    init: InitMode = Field(
        default=InitMode.PLAN,
        description=(
            "plan: start from the take-off plan; coarse: from the plan off by "
            "coarse_position_m per axis and coarse_yaw_deg of yaw (seeded), localized again "
            "by the cold start; unknown: no prior, the cold start localizes every neighbour"
        ),
    )
    coarse_position_m: NonNegFloat = Field(
        default=2.0, description="init coarse: the plan's position error [m per axis, std]"
    )
    coarse_yaw_deg: NonNegFloat = Field(
        default=45.0, description="init coarse: the plan's yaw error [deg, std]"
    )
    coldstart: ColdStartSettings = ColdStartSettings()
    init_noise_m: NonNegFloat = Field(
        default=0.1, description="noise of the take-off plan the agents start from [m per axis]"
    )
    stale_after_frames: Annotated[int, Field(ge=1)] = 10
    max_neighbours: Annotated[int, Field(ge=1)] | None = Field(
        default=None,
        description=(
            "estimate at most this many neighbours (K): those in UWB range, nearest first, "
            "with hysteresis (agents/neighbourhood.py); null: every other drone"
        ),
    )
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


class NetworkConfig(Model):
    """Zenoh topology. ``router``: the launcher hosts a router session on loopback and
    every process is a client. ``peer``: every process is a peer listening on its own
    loopback port and connecting to all the others (explicit endpoints, no scouting)."""

    mode: Literal["router", "peer"] = "router"
    radio_range_m: PositiveFloat | None = Field(
        default=None,
        description=(
            "simulated radio range [m]: an agent hears (takes pvo, poses and state from) "
            "only the drones this close this frame, which the world tells it with its "
            "sensors (SensorsMsg.heard_ids); null: everyone hears everyone"
        ),
    )
    radio_loss_at_range: Probability = Field(
        default=0.0,
        description=(
            "with radio_range_m: the probability that a link is lost for a frame grows "
            "linearly with the distance, from 0 at half the range to this at the range "
            "(seeded, faults/radio.py)"
        ),
    )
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
            "frame's sensors already came or its PGO would end past 80% of the period, "
            "yet runs one at least every 8th frame, behind or not; "
            "such frames end with the Kalman update and count as pgo_skipped. Lockstep "
            "never skips"
        ),
    )
    realtime_nice: Annotated[int, Field(ge=0, le=19)] = Field(
        default=5,
        description=(
            "realtime: each agent lowers its own scheduling priority by this niceness, so "
            "the world, the router and the recorder, which stand in for the drones' "
            "sensors and radio, keep their rate when the agents want more CPU than the "
            "machine has (the agents then fall behind and shed work, agents/agent.py; "
            "measured on 2 cores at 16 drones without it: the world published at 0.7 x "
            "its rate). 0: as the launcher"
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
