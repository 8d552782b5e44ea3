"""Sensors: PVO increments, UWB ranges and camera detections (fakes, caps, labels)."""

from __future__ import annotations

import numpy as np

from estimator.geometry import make_pose, so3_log
from swarm_runtime.scenario import CameraConfig, PvoConfig, UwbConfig
from swarm_runtime.scenario.formation import rotation_ypr
from swarm_runtime.world.sensors import (
    detections,
    pvo_increments,
    sample_fov_cap,
    uwb_ranges,
)
from swarm_runtime.world.visibility import in_fov, relative_in_body


def _cam(**fields: object) -> CameraConfig:
    return CameraConfig.model_validate(fields)


def _pvo(**fields: object) -> PvoConfig:
    return PvoConfig.model_validate(fields)


def _uwb(**fields: object) -> UwbConfig:
    return UwbConfig.model_validate(fields)


def _ring(n: int, radius: float = 5.0) -> np.ndarray:
    """(n, 4, 4) level drones on a circle, all facing the centre (yaw = angle + pi)."""
    ang = 2 * np.pi * np.arange(n) / n
    pos = np.column_stack([radius * np.cos(ang), radius * np.sin(ang), np.full(n, 1.5)])
    return make_pose(rotation_ypr(ang + np.pi, np.zeros(n), np.zeros(n)), pos)


def test_pvo_frame_zero_is_identity_and_noise_free_is_exact() -> None:
    rng = np.random.default_rng(0)
    poses = _ring(4)
    np.testing.assert_array_equal(
        pvo_increments(None, poses, _pvo(), rng), np.tile(np.eye(4), (4, 1, 1))
    )
    moved = poses.copy()
    moved[:, :3, 3] += [0.2, 0.1, 0.0]
    exact = _pvo(trans_noise_m=0.0, rot_noise_deg=0.0)
    dT = pvo_increments(poses, moved, exact, rng)
    np.testing.assert_allclose(poses @ dT, moved, atol=1e-12)


def test_pvo_noise_has_the_configured_spread() -> None:
    rng = np.random.default_rng(1)
    poses = np.tile(np.eye(4), (2000, 1, 1))
    dT = pvo_increments(poses, poses, _pvo(trans_noise_m=0.1, rot_noise_deg=2.0), rng)
    assert abs(dT[:, :3, 3].std() - 0.1) < 0.005
    assert abs(np.rad2deg(so3_log(dT[:, :3, :3])).std() - 2.0) < 0.1
    np.testing.assert_allclose(
        dT[:, :3, :3] @ np.swapaxes(dT[:, :3, :3], 1, 2),
        np.tile(np.eye(3), (2000, 1, 1)),
        atol=1e-12,
    )


def test_uwb_exact_ranges_nan_on_self_max_range_and_dropout() -> None:
    rng = np.random.default_rng(2)
    pos = np.array([[0.0, 0, 0], [3.0, 4.0, 0], [40.0, 0, 0]])
    clean = _uwb(noise_m=0.0, dropout=0.0, max_range_m=30.0)
    r = uwb_ranges(pos, np.zeros((3, 3), dtype=bool), clean, rng)
    assert np.isnan(np.diag(r)).all()
    assert r[0, 1] == 5.0 and r[1, 0] == 5.0
    assert np.isnan(r[0, 2]) and np.isnan(r[2, 0])
    dropped = uwb_ranges(pos, np.zeros((3, 3), dtype=bool), _uwb(dropout=1.0), rng)
    assert np.isnan(dropped).all()


def test_uwb_nlos_bias_is_positive_and_only_when_blocked() -> None:
    rng = np.random.default_rng(3)
    pos = np.array([[0.0, 0, 0], [10.0, 0, 0]])
    blocked = np.array([[False, True], [True, False]])
    cfg = _uwb(noise_m=0.0, dropout=0.0, nlos_bias_m=0.2)
    r = np.array([uwb_ranges(pos, blocked, cfg, rng)[0, 1] for _ in range(500)])
    assert r.min() >= 10.2 and 10.25 < r.mean() < 10.35  # 0.2 * (1 + 0.5 * 0.798)
    assert uwb_ranges(pos, np.zeros_like(blocked), cfg, rng)[0, 1] == 10.0


def test_fov_cap_samples_are_unit_and_inside_the_cap() -> None:
    b = sample_fov_cap((4000,), 120.0, np.random.default_rng(4))
    np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0)
    assert in_fov(b, 120.0).all()
    assert abs(b[:, 0].mean() - 0.75) < 0.01  # uniform on the cap: E[cos] = (1 + cos 60) / 2
    assert sample_fov_cap((3, 0), 180.0, np.random.default_rng(0)).shape == (3, 0, 3)


def test_fakes_fill_free_slots_often_enough() -> None:
    rng = np.random.default_rng(5)
    poses = _ring(3)
    nobody = np.zeros((3, 3), dtype=bool)
    cam = _cam(fake_prob=0.1, slots=8)
    frames = [detections(poses, nobody, cam, rng) for _ in range(1000)]
    with_fake = [bool((lab == -1).any()) for dets in frames for _, lab in dets]
    assert np.mean(with_fake) > 0.40  # 1 - 0.9**8 = 0.57 expected
    counts = [len(lab) for dets in frames for _, lab in dets]
    assert abs(np.mean(counts) - 0.8) < 0.05


def test_detections_unit_in_fov_and_labelled_with_the_truth() -> None:
    rng = np.random.default_rng(6)
    poses = _ring(6)
    visible = ~np.eye(6, dtype=bool)
    cam = _cam(fov_deg=120.0, bearing_noise=0.0, miss_prob=0.0, fake_prob=0.3, slots=8)
    truth = relative_in_body(poses)
    truth /= np.where(np.eye(6, dtype=bool), 1.0, np.linalg.norm(truth, axis=-1))[..., None]
    for i, (b, lab) in enumerate(detections(poses, visible, cam, rng)):
        np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0)
        assert in_fov(b, 120.0).all()
        real = lab >= 0
        assert len(set(lab[real].tolist())) == real.sum()
        np.testing.assert_allclose(b[real], truth[i, lab[real]], atol=1e-12)
        expected = {j for j in range(6) if j != i and in_fov(truth[i, j], 120.0)}
        assert set(lab[real].tolist()) == expected


def test_noisy_bearings_stay_unit_and_in_fov() -> None:
    rng = np.random.default_rng(7)
    poses = _ring(8)
    cam = _cam(fov_deg=90.0, bearing_noise=0.05, slots=10)
    for b, _ in detections(poses, ~np.eye(8, dtype=bool), cam, rng):
        np.testing.assert_allclose(np.linalg.norm(b, axis=1), 1.0)
        assert in_fov(b, 90.0).all()


def test_slots_cap_the_real_detections_and_zero_slots_is_empty() -> None:
    rng = np.random.default_rng(8)
    poses = _ring(6)
    visible = ~np.eye(6, dtype=bool)
    cam = _cam(fov_deg=360.0, miss_prob=0.0, fake_prob=1.0, slots=2)
    for b, lab in detections(poses, visible, cam, rng):
        assert b.shape == (2, 3) and (lab >= 0).all()
    for b, lab in detections(poses, visible, _cam(slots=0), rng):
        assert b.shape == (0, 3) and lab.shape == (0,)


def test_misses_and_determinism() -> None:
    poses = _ring(5)
    visible = ~np.eye(5, dtype=bool)
    blind = _cam(fov_deg=360.0, miss_prob=1.0, fake_prob=0.0)
    assert all(
        len(lab) == 0 for _, lab in detections(poses, visible, blind, np.random.default_rng(0))
    )
    cam = _cam(fov_deg=360.0)
    a = detections(poses, visible, cam, np.random.default_rng(9))
    b = detections(poses, visible, cam, np.random.default_rng(9))
    for (ba, la), (bb, lb) in zip(a, b, strict=True):
        np.testing.assert_array_equal(ba, bb)
        np.testing.assert_array_equal(la, lb)
