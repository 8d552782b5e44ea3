"""The radio range: who hears whom from the true positions, and the loss near the range."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_runtime.faults.radio import heard_matrix, loss_probability
from swarm_runtime.scenario import NetworkConfig


def _line(*x: float) -> np.ndarray:
    """(N, 3) drones on the x axis at ``x`` [m]."""
    return np.array([[v, 0.0, 1.5] for v in x])


def test_no_radio_range_hears_everyone_and_draws_nothing() -> None:
    rng = np.random.default_rng(1)
    state = rng.bit_generator.state
    assert heard_matrix(_line(0, 100, 5000), NetworkConfig(), rng) is None
    assert rng.bit_generator.state == state


def test_heard_is_the_truth_within_the_range() -> None:
    pos = _line(0.0, 10.0, 30.0, 30.0 + 1e-9, 70.0)
    net = NetworkConfig(radio_range_m=30.0)
    heard = heard_matrix(pos, net, np.random.default_rng(0))
    assert heard is not None
    d = np.abs(pos[:, None, 0] - pos[None, :, 0])
    np.testing.assert_array_equal(heard, d <= 30.0)
    assert heard.diagonal().all() and (heard == heard.T).all()
    assert heard[0, 2] and not heard[0, 3] and not heard[4, :4].any()  # 30 m in, beyond out


def test_loss_grows_linearly_from_half_the_range() -> None:
    d = np.array([0.0, 10.0, 16.0, 20.0, 24.0, 28.0, 32.0, 32.5])
    np.testing.assert_allclose(
        loss_probability(d, 32.0, 0.4), [0.0, 0.0, 0.0, 0.1, 0.2, 0.3, 0.4, 1.0]
    )


def test_lossy_links_are_lost_at_their_rate_and_seeded() -> None:
    # drone 0 at the origin, 200 drones at 24 m (loss 0.2 x 0.5 = 0.1) and 200 at 10 m (none)
    pos = _line(0.0, *([24.0] * 200), *([10.0] * 200))
    net = NetworkConfig(radio_range_m=32.0, radio_loss_at_range=0.2)
    frames = [heard_matrix(pos, net, np.random.default_rng(7)) for _ in range(2)]
    assert frames[0] is not None and frames[1] is not None
    np.testing.assert_array_equal(frames[0], frames[1])  # the same seed, the same links
    rng = np.random.default_rng(7)
    lost = []
    for _ in range(20):
        heard = heard_matrix(pos, net, rng)
        assert heard is not None
        lost.append(1.0 - heard[0, 1:201].mean())
    assert np.mean(lost) == pytest.approx(0.1, abs=0.02)
    heard = heard_matrix(pos, net, rng)
    assert heard is not None and heard[0, 201:].all()  # within half the range: never lost
    assert heard.diagonal().all()
