"""The flight a scenario describes: the world, the formation and its path, the take-off
plan the agents are given, and the sensors."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from swarm_runtime.scenario.base import (
    MAX_FORMATION_DRONES,
    Model,
    NonNegFloat,
    PositiveFloat,
    Probability,
)

MAX_TREES = 50_000  # random trees of one forest (swarm-128: 12 thousand)


class Cylinder(Model):
    """A vertical cylinder obstacle (tree trunk) from the ground up to ``height_m``."""

    x_m: float
    y_m: float
    radius_m: PositiveFloat
    height_m: PositiveFloat = 20.0


class ForestConfig(Model):
    """Random trees (vertical cylinders) drawn uniformly in the area from the seed."""

    count: Annotated[int, Field(ge=0, le=MAX_TREES)] = 0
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


class WorldConfig(Model):
    """The simulated environment; world frame W: x forward along the path, z up."""

    area_m: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = (70.0, 30.0, 3.0)
    forest: ForestConfig = ForestConfig()
    obstacles: tuple[Cylinder, ...] = ()


class FormationConfig(Model):
    """The formation of ``drones`` drones whose centre follows the trajectory.

    ``layout: ring``: drone k sits at angle 2*pi*k/N + spin*t on a horizontal circle of
    ``radius_m``. ``layout: lattice``: the drones fill a near-square horizontal grid
    (``lattice_shape``: rows = floor(sqrt(N)) along y, cols = ceil(N / rows) along x, the
    last row short and centred), ``spacing_m`` apart, centred on the formation centre and turned
    rigidly by spin*t about it; with ``breathe_m`` the spacing is ``spacing_m +
    breathe_m * sin(2*pi*t / breathe_period_s)``. Both layouts: altitude ``altitude_m`` +
    ``altitude_spread_m`` * sin(2*pi*k/N + phase); each drone's yaw is its base yaw
    (``facing``) plus a wobble of ``yaw_wobble_deg`` amplitude at ``yaw_wobble_hz`` with a
    per-drone phase, so which neighbours are visible changes.
    """

    drones: Annotated[int, Field(ge=1, le=MAX_FORMATION_DRONES)] = 5
    layout: Literal["ring", "lattice"] = Field(
        default="ring",
        description="ring: a circle of radius_m; lattice: a near-square grid spacing_m apart",
    )
    radius_m: PositiveFloat = Field(default=4.0, description="ring: its radius [m]")
    spacing_m: PositiveFloat = Field(
        default=10.0, description="lattice: distance between grid neighbours [m]"
    )
    breathe_m: NonNegFloat = Field(
        default=0.0,
        description=(
            "lattice: amplitude of a sinusoidal change of the spacing [m] (0: rigid), so "
            "pairs pass out of sensor and radio range and back; < spacing_m"
        ),
    )
    breathe_period_s: PositiveFloat = Field(
        default=20.0, description="lattice: period of the spacing's sine [s]"
    )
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

    @model_validator(mode="after")
    def _breathing(self) -> FormationConfig:
        if self.breathe_m > 0.0 and self.layout != "lattice":
            raise ValueError("breathe_m applies to layout: lattice only")
        if self.breathe_m >= self.spacing_m:
            raise ValueError(
                f"breathe_m {self.breathe_m} must be below spacing_m {self.spacing_m} (the "
                "spacing would reach zero)"
            )
        return self


class TrajectoryConfig(Model):
    """Path of the formation centre: a straight line along +x with a lateral sine."""

    start_m: tuple[float, float] = (-26.0, 0.0)
    length_m: NonNegFloat = 52.0
    lateral_amplitude_m: NonNegFloat = 2.0
    lateral_period_s: PositiveFloat = 15.0


class CameraConfig(Model):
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


class LedConfig(Model):
    """IR LEDs of the observed drone, emitting in a cone around its body -x axis."""

    cone_half_angle_deg: Annotated[float, Field(gt=0.0, le=180.0)] = 150.0


class UwbConfig(Model):
    """Ultra-wideband ranges between every pair of drones (they carry IDs)."""

    noise_m: NonNegFloat = 0.05
    dropout: Probability = 0.02
    max_range_m: PositiveFloat = 30.0
    nlos_bias_m: NonNegFloat = Field(
        default=0.2, description="mean positive bias when the line is blocked"
    )


class PvoConfig(Model):
    """Pseudo visual odometry: true increment per frame plus noise (per axis)."""

    trans_noise_m: NonNegFloat = 0.1
    rot_noise_deg: NonNegFloat = 1.0


class SensorsConfig(Model):
    camera: CameraConfig = CameraConfig()
    led: LedConfig = LedConfig()
    uwb: UwbConfig = UwbConfig()
    pvo: PvoConfig = PvoConfig()


class TakeoffPose(Model):
    """Where one drone takes off, as the agents are told: position and attitude in the
    world frame W (yaw about z, then pitch, then roll, as the formation's poses)."""

    position_m: tuple[float, float, float]
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
