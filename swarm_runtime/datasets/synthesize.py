"""A recorded flight as the agents' frames: what the dataset has is kept, what it lacks is
synthesized, and the import says which.

- UWB ranges: kept, at their own times: a range joins its observer's sensors in the frame
  nearest to when it was measured (several in one frame: their mean); frames without one
  carry none (MILUV: about one per pair every two seconds).
- Odometry: the robots' own where the dataset has it (``OdometrySource.OWN``: its
  increments between frames, no noise added), else synthesized from the motion capture
  with the paper's PVO noise (:func:`swarm_runtime.world.sensors.pvo_increments`).
- Camera detections: synthesized from the motion capture through the simulator's camera
  model (field of view, LED cone, range, the obstacles the dataset tracks, noise, misses,
  fakes: :mod:`swarm_runtime.world.sensors`), since no dataset has anonymous bearings of
  the teammates.
- Ground truth: the motion capture at the frame times.

The frames become :class:`~swarm_runtime.world.WorldFrame` s and then wire messages
through the simulator feed's own functions (:mod:`swarm_runtime.world.feed`).
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from estimator.geometry import pose_inv, rotvec_of
from swarm_runtime.datasets.flight import RealFlight, Trajectory
from swarm_runtime.errors import DatasetError
from swarm_runtime.scenario import CameraConfig, LedConfig, PvoConfig, Scenario, scenario_from_dict
from swarm_runtime.world import WorldFrame
from swarm_runtime.world.feed import FeedFrame, sensor_messages, truth_message
from swarm_runtime.world.sensors import detections, pvo_increments
from swarm_runtime.world.simulator import DroneSensors
from swarm_runtime.world.visibility import blocked_matrix, visible_matrix

log = logging.getLogger(__name__)

MIN_PVO_SIGMA_M = 0.005  # [m] floor of the noise a robot's own odometry is given
MIN_PVO_SIGMA_DEG = 0.1  # [deg]
STATIC_M = 0.05  # [m] a robot whose motion capture moves less is static


class OdometrySource(StrEnum):
    """Where the frames' odometry comes from."""

    OWN = "own"  # the robots' own odometry (the dataset must have it)
    MOCAP = "mocap"  # the motion capture with the paper's PVO noise


@dataclass(frozen=True)
class ImportSettings:
    """rate_hz: frame rate [Hz]; seed: of the synthesized parts; odometry: its source
    (None: the robots' own if the dataset has it); camera, led, pvo: the models of the
    synthesized detections and odometry (the simulator's defaults)."""

    rate_hz: float = 10.0
    seed: int = 0
    odometry: OdometrySource | None = None
    camera: CameraConfig = field(default_factory=CameraConfig)
    led: LedConfig = field(default_factory=LedConfig)
    pvo: PvoConfig = field(default_factory=PvoConfig)


@dataclass(frozen=True)
class Imported:
    """The flight as frames, the scenario to replay it with, and what was synthesized and
    kept (one line each, for the recording's metadata, run.json and metrics.json)."""

    scenario: Scenario
    frames: list[FeedFrame]
    synthesized: tuple[str, ...]
    kept: tuple[str, ...]


def synthesize(flight: RealFlight, settings: ImportSettings) -> Imported:
    """The frames of ``flight`` at ``settings.rate_hz`` over the time every robot's motion
    capture covers (DatasetError if it is shorter than two frames)."""
    source = settings.odometry or (OdometrySource.OWN if flight.odometry else OdometrySource.MOCAP)
    if source is OdometrySource.OWN and not flight.odometry:
        raise DatasetError(f"{flight.source}: the dataset has no odometry of its own")
    odometry = _held(flight, settings) if source is OdometrySource.OWN else None
    t0, t1 = _span(flight, odometry)
    times = t0 + np.arange(int(np.floor((t1 - t0) * settings.rate_hz)) + 1) / settings.rate_hz
    if times.size < 2:
        raise DatasetError(f"{flight.source}: under two frames of motion capture for every robot")
    poses = np.stack([m.poses_at(times) for m in flight.mocap], axis=1)  # (F, N, 4, 4)
    pvo = settings.pvo if odometry is None else _own_noise(poses, odometry, times)
    frames = _frames(flight, settings, times, poses, odometry, pvo)
    synthesized = ["camera detections: bearings from the motion capture through the camera model"]
    kept = ["UWB ranges between the robots, at their own times", "ground truth: motion capture"]
    kept += list(flight.notes)
    if odometry is None:
        synthesized.append(
            f"odometry: the motion capture with PVO noise {pvo.trans_noise_m:g} m, "
            f"{pvo.rot_noise_deg:g} deg per axis per frame"
        )
    else:
        kept.append("odometry: the robots' own (wheel odometry)")
    scenario = _scenario(flight, settings, poses[0], len(times), pvo, synthesized)
    return Imported(scenario, frames, tuple(synthesized), tuple(kept))


def _span(flight: RealFlight, odometry: tuple[Trajectory, ...] | None) -> tuple[float, float]:
    tracks = list(flight.mocap) + list(odometry or ())
    return max(t.span_s[0] for t in tracks), min(t.span_s[1] for t in tracks)


def _held(flight: RealFlight, settings: ImportSettings) -> tuple[Trajectory, ...]:
    """The robots' own odometry, each held at its first pose back to the start of the
    motion capture when the robot stands still until its odometry begins (a robot that
    publishes nothing until it moves: TIERS's static robots)."""
    assert flight.odometry is not None
    start = max(m.span_s[0] for m in flight.mocap)
    out = []
    for mocap, odo in zip(flight.mocap, flight.odometry, strict=True):
        t_first = odo.span_s[0]
        if t_first > start:
            before = mocap.poses_at(np.linspace(start, min(t_first, mocap.span_s[1]), 20))
            if np.linalg.norm(before[:, :3, 3] - before[0, :3, 3], axis=1).max() < STATIC_M:
                odo = Trajectory(
                    np.concatenate([[start], odo.times_s]),
                    np.concatenate([odo.positions[:1], odo.positions]),
                    np.concatenate([odo.quaternions[:1], odo.quaternions]),
                )
        out.append(odo)
    return tuple(out)


def _own_noise(poses: np.ndarray, odometry: tuple[Trajectory, ...], times: np.ndarray) -> PvoConfig:
    """The robots' own odometry's error per frame against the motion capture (std per
    axis over every robot and frame), as the PVO noise the estimator assumes."""
    e_t, e_r = [], []
    for i, odo in enumerate(odometry):
        own = odo.poses_at(times)
        d_odo = pose_inv(own[:-1]) @ own[1:]
        d_true = pose_inv(poses[:-1, i]) @ poses[1:, i]
        err = pose_inv(d_true) @ d_odo
        e_t.append(err[:, :3, 3])
        e_r.append(rotvec_of(err))
    sigma_t = float(np.std(np.concatenate(e_t)))
    sigma_r = float(np.rad2deg(np.std(np.concatenate(e_r))))
    return PvoConfig(
        trans_noise_m=max(sigma_t, MIN_PVO_SIGMA_M), rot_noise_deg=max(sigma_r, MIN_PVO_SIGMA_DEG)
    )


def _frames(
    flight: RealFlight,
    settings: ImportSettings,
    times: np.ndarray,
    poses: np.ndarray,
    odometry: tuple[Trajectory, ...] | None,
    pvo: PvoConfig,
) -> list[FeedFrame]:
    rng_pvo, rng_cam = (
        np.random.default_rng(s) for s in np.random.SeedSequence(settings.seed).spawn(2)
    )
    ranges = _binned(flight, times, settings.rate_hz)
    odo = None if odometry is None else np.stack([o.poses_at(times) for o in odometry], axis=1)
    obstacles = np.asarray(flight.obstacles, dtype=float).reshape(-1, 4)
    n = len(flight.robots)
    out = []
    for k in range(times.size):
        P = poses[k]
        if odo is None:
            dT = pvo_increments(poses[k - 1] if k else None, P, pvo, rng_pvo)
        else:
            dT = np.tile(np.eye(4), (n, 1, 1)) if k == 0 else pose_inv(odo[k - 1]) @ odo[k]
        blocked = blocked_matrix(P[:, :3, 3], obstacles)
        visible = visible_matrix(P, obstacles, settings.camera, settings.led, blocked)
        dets = detections(P, visible, settings.camera, rng_cam)
        sensors = tuple(
            DroneSensors(i, dT[i], ranges[k, i], b, lab) for i, (b, lab) in enumerate(dets)
        )
        wf = WorldFrame(k, k / settings.rate_hz, P, visible, sensors, blocked)
        out.append(FeedFrame(truth_message(wf), tuple(sensor_messages(wf))))
    return out


def _binned(flight: RealFlight, times: np.ndarray, rate_hz: float) -> np.ndarray:
    """(F, N, N) each frame's ranges [m]: [k, i, j] the mean of robot i's ranges to j
    measured nearest to frame k, nan where none."""
    n, f, g = len(flight.robots), times.size, flight.ranges
    k = np.round((g.times_s - times[0]) * rate_hz).astype(np.int64)
    ok = (k >= 0) & (k < f) & (g.observer != g.target)
    total, count = np.zeros((f, n, n)), np.zeros((f, n, n))
    np.add.at(total, (k[ok], g.observer[ok], g.target[ok]), g.range_m[ok])
    np.add.at(count, (k[ok], g.observer[ok], g.target[ok]), 1.0)
    with np.errstate(invalid="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1.0), np.nan)


def _scenario(
    flight: RealFlight,
    settings: ImportSettings,
    poses0: np.ndarray,
    frames: int,
    pvo: PvoConfig,
    synthesized: list[str],
) -> Scenario:
    """The scenario to replay the flight with: its drones, rate and length, the take-off
    plan from the motion capture at t = 0, and the sensor models of what was synthesized."""
    ypr = [_yaw_pitch_roll(T[:3, :3]) for T in poses0]
    takeoff = [
        {"position_m": [float(x) for x in T[:3, 3]], "yaw_deg": y, "pitch_deg": p, "roll_deg": r}
        for T, (y, p, r) in zip(poses0, ypr, strict=True)
    ]
    data: dict[str, Any] = {
        "name": re.sub(r"[^A-Za-z0-9_.-]", "-", flight.name),
        "description": f"{flight.source}, imported by swarm import; synthesized: "
        + "; ".join(synthesized),
        "seed": settings.seed,
        "duration_s": frames / settings.rate_hz,
        "rate_hz": settings.rate_hz,
        "formation": {"drones": len(flight.robots)},
        "takeoff": takeoff,
        "sensors": {
            "camera": settings.camera.model_dump(mode="json"),
            "led": settings.led.model_dump(mode="json"),
            "pvo": pvo.model_dump(mode="json"),
        },
        "estimator": {"coldstart": {"range_max_age_s": range_age_s(flight)}},
    }
    return scenario_from_dict(data, origin=f"{flight.source} (imported scenario)")


def _yaw_pitch_roll(R: np.ndarray) -> tuple[float, float, float]:
    """Angles [deg] with R = Rz(yaw) Ry(pitch) Rx(roll) (the take-off plan's convention)."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    return (
        float(np.rad2deg(np.arctan2(R[1, 0], R[0, 0]))),
        float(np.rad2deg(pitch)),
        float(np.rad2deg(np.arctan2(R[2, 1], R[2, 2]))),
    )


def range_age_s(flight: RealFlight) -> float:
    """How long the cold start keeps a pair's last range: 1.5 x the median time between
    two ranges of one pair (MILUV: about 2 s), within [1.5 s, 5 s]."""
    g, gaps = flight.ranges, list[float]()
    for a in np.unique(g.observer):
        for b in np.unique(g.target[g.observer == a]):
            t = np.sort(g.times_s[(g.observer == a) & (g.target == b)])
            gaps.extend(float(x) for x in np.diff(t)[np.diff(t) > 0])
    return float(np.clip(1.5 * np.median(gaps), 1.5, 5.0)) if gaps else 1.5
