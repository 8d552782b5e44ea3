"""The faults a scenario injects (settings only; where each is applied:
:mod:`swarm_runtime.faults`)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from swarm_runtime.scenario.base import DroneId, Model, NonNegFloat, Probability


class LinkLossOverride(Model):
    """Loss probability of one directed link ``src -> dst`` (optionally one topic)."""

    src: DroneId
    dst: DroneId
    packet_loss: Probability
    topic: Literal["pvo", "poses"] | None = None


class DelayModel(Model):
    """One-way delay of a message: ``mean_ms`` plus a normal jitter of standard deviation
    ``jitter_ms``, never below zero. Messages of one link overtake each other where the
    jitter exceeds their spacing (reordering follows from the jitter, it is not forced)."""

    mean_ms: NonNegFloat = 0.0
    jitter_ms: NonNegFloat = 0.0


class LinkDelayOverride(DelayModel):
    """The delay of one directed link ``src -> dst`` (optionally one topic)."""

    src: DroneId
    dst: DroneId
    topic: Literal["pvo", "poses", "state"] | None = None


class RateCap(Model):
    """A rate cap per sending agent: a token bucket of ``burst_bytes`` refilled at
    ``bytes_per_s``; what finds no token waits in a queue of at most ``queue_bytes``, and
    what does not fit is dropped (counted as throttled). Sizes are wire bytes (payload +
    the meter's per-message overhead)."""

    bytes_per_s: Annotated[float, Field(gt=0.0)]
    burst_bytes: Annotated[float, Field(gt=0.0)] = 1000.0
    queue_bytes: NonNegFloat = 4000.0


class BurstLoss(Model):
    """Gilbert-Elliott bursty loss per directed link: a good and a bad state, each with
    its own loss rate, and per-message transition probabilities between them."""

    p_good_to_bad: Probability = 0.05
    p_bad_to_good: Probability = 0.3
    loss_good: Probability = 0.0
    loss_bad: Probability = 0.8


class TimeWindow(Model):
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

    groups: tuple[tuple[DroneId, ...], ...]


class CameraBlackout(TimeWindow):
    """During the window the listed drones' cameras see nothing (an occlusion burst)."""

    drones: tuple[DroneId, ...]


class FakeBurst(TimeWindow):
    """During the window every empty camera slot holds a fake with this probability."""

    fake_prob: Probability


class UwbFault(TimeWindow):
    """During the window UWB ranges drop out and/or carry this NLOS bias."""

    dropout: Probability = 0.0
    nlos_bias_m: NonNegFloat = 0.0


class Crash(Model):
    """SIGKILL of drone ``drone``'s agent at ``at_s``; restarted after ``restart_after_s``."""

    drone: DroneId
    at_s: NonNegFloat
    restart_after_s: NonNegFloat | None = None


class LateJoin(Model):
    """Drone ``drone``'s agent starts only at ``at_s`` (the drone flies from the start)."""

    drone: DroneId
    at_s: NonNegFloat


class FaultsConfig(Model):
    """Injected faults, all drawn from the scenario seed (reproducible)."""

    packet_loss: Probability = Field(
        default=0.0, description="probability that a message on a directed agent link is lost"
    )
    topic_loss: dict[Literal["pvo", "poses"], Probability] = Field(
        default_factory=dict, description="per-topic loss probability (replaces packet_loss)"
    )
    link_loss: tuple[LinkLossOverride, ...] = ()
    burst: BurstLoss | None = None
    delay: DelayModel = Field(
        default_factory=DelayModel,
        description="one-way delay of every agent-to-agent message (mean plus jitter) [ms]",
    )
    topic_delay: dict[Literal["pvo", "poses", "state"], DelayModel] = Field(
        default_factory=dict, description="per-topic delay (replaces delay)"
    )
    link_delay: tuple[LinkDelayOverride, ...] = ()
    rate_cap: RateCap | None = Field(
        default=None, description="a rate cap on what each agent sends (a token bucket)"
    )
    partitions: tuple[Partition, ...] = ()
    camera_blackouts: tuple[CameraBlackout, ...] = ()
    fake_bursts: tuple[FakeBurst, ...] = ()
    uwb_faults: tuple[UwbFault, ...] = ()
    crashes: tuple[Crash, ...] = ()
    late_joins: tuple[LateJoin, ...] = ()
    restart_on_failure: bool = Field(
        default=False, description="restart an agent that dies unplanned (the run goes on)"
    )
