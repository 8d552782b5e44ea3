"""Shared fakes and numeric tools for the test suite (one copy, imported by the tests)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numpy as np

from estimator.geometry import so3_exp
from estimator.pgo import (
    DetectionFactors,
    FactorBlock,
    PairRangeFactors,
    PoseGraph,
    RangeFactors,
    ShareFactors,
    Variables,
)

F = TypeVar("F", bound=FactorBlock)


def numeric_jacobian(
    f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float = 1e-6
) -> np.ndarray:
    """Central finite-difference Jacobian of ``f`` at ``x``.

    f: maps an (n,) vector to an (m,) or any-shaped array (flattened).
    x: (n,) evaluation point.
    Returns (m, n).
    """
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx[k] = h
        cols.append((np.ravel(f(x + dx)) - np.ravel(f(x - dx))) / (2.0 * h))
    return np.stack(cols, axis=1)


def assert_jacobian_close(J: np.ndarray, J_num: np.ndarray, rtol: float = 1e-6) -> None:
    """Analytic vs numeric Jacobian, relative to the Jacobian's scale (at least 1)."""
    assert J.shape == J_num.shape
    scale = max(1.0, float(np.max(np.abs(J_num))))
    err = float(np.max(np.abs(J - J_num)))
    assert err <= rtol * scale, f"max |J - J_num| = {err:.3e} > {rtol:.1e} * {scale:.3e}"


def assert_block_jacobians(
    block: FactorBlock, prior_R: np.ndarray, phi: np.ndarray, t: np.ndarray
) -> None:
    """A factor block's Jacobian blocks, placed at their variables' halves, against the
    numeric Jacobian of its residual w.r.t. every variable (zero where none is declared).

    prior_R: (P, 3, 3); phi: (P, 3) [rad]; t: (P, 3) [m] (the variables to evaluate at).
    """
    p = t.shape[0]

    def residual(flat: np.ndarray) -> np.ndarray:
        xb = flat.reshape(p, 6)
        return block.evaluate(Variables(prior_R, xb[:, :3], xb[:, 3:])).residual

    ev = block.evaluate(Variables(prior_R, phi, t))
    n, dim = block.size, block.dim
    assert ev.residual.shape == (n, dim)
    num = numeric_jacobian(residual, np.concatenate([phi, t], axis=1).ravel())
    analytic = np.zeros((n, dim, p, 6))
    for (slot, half), J in zip(block.layout, ev.jacobians, strict=True):
        assert J.shape == (n, dim, 3)
        idx = block.variables[slot]
        keep = idx >= 0  # the reference drone does not move: no derivative
        analytic[np.flatnonzero(keep), :, idx[keep], half : half + 3] += J[keep]
    assert_jacobian_close(analytic.reshape(n * dim, 6 * p), num)


def random_rotations(rng: np.random.Generator, n: int, max_angle: float = np.pi) -> np.ndarray:
    """(n, 3, 3) random rotations with angles uniform in [0, max_angle) [rad]."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0.0, max_angle, size=(n, 1))
    return so3_exp(axis * angle)


def truth_graph(
    rng: np.random.Generator,
    p: int,
    *,
    prior_rot_noise: float = 0.0,
    prior_pos_noise: float = 0.0,
    meas_noise: float = 0.0,
    prior_var_t: float = 1.0,
    prior_var_r: float = 0.1,
    meas_var: float = 0.01,
) -> tuple[PoseGraph, np.ndarray, np.ndarray]:
    """A graph with every factor type built from random true poses.

    Every neighbour gets one detection and one range; every ordered pair (i, j), i != j,
    and every (i, k) with the reference drone k (share_dst = -1) gets a share. Priors are
    the truth perturbed by ``prior_rot_noise`` [rad] and ``prior_pos_noise`` [m] per axis;
    measurements by ``meas_noise`` [m] per axis.
    Returns (graph, R_true (p, 3, 3), t_true (p, 3) [m; reference body frame]).
    """
    R = random_rotations(rng, p)
    t = rng.uniform(-5.0, 5.0, size=(p, 3))
    prior_R = R @ so3_exp(rng.normal(scale=prior_rot_noise, size=(p, 3)))
    prior_t = t + rng.normal(scale=prior_pos_noise, size=(p, 3))
    idx = np.arange(p)
    src, dst = [], []
    for i in range(p):
        for j in [-1, *range(p)]:
            if j != i:
                src.append(i)
                dst.append(j)
    src_a, dst_a = np.array(src, dtype=np.int64), np.array(dst, dtype=np.int64)
    t_dst = np.where((dst_a >= 0)[:, None], t[np.maximum(dst_a, 0)], 0.0)
    share_t = np.einsum("sba,sb->sa", R[src_a], t_dst - t[src_a])
    share_t = share_t + rng.normal(scale=meas_noise, size=share_t.shape)
    graph = PoseGraph(
        prior_R=prior_R,
        prior_t=prior_t,
        prior_var_t=np.full(p, prior_var_t),
        prior_var_r=np.full(p, prior_var_r),
        factors=(
            DetectionFactors(
                idx, t + rng.normal(scale=meas_noise, size=(p, 3)), np.full(p, meas_var)
            ),
            RangeFactors(
                idx,
                np.linalg.norm(t, axis=1) + rng.normal(scale=meas_noise, size=p),
                np.full(p, meas_var),
            ),
            ShareFactors(src_a, dst_a, share_t, np.full(src_a.size, meas_var)),
        ),
    )
    return graph, R, t


def factors_of(graph: PoseGraph, kind: type[F]) -> list[F]:
    """The graph's factor blocks of one kind, in order."""
    return [b for b in graph.factors if isinstance(b, kind)]


def every_kind(rng: np.random.Generator, p: int) -> list[FactorBlock]:
    """One block of each kind over p variables, with several factors on one variable and
    shares and pair ranges of the reference drone (-1)."""
    idx = np.array([0, 2, 2, p - 1])
    src = np.array([0, 1, 2, 2, p - 1])
    dst = np.array([1, -1, 0, -1, 1])
    var = rng.uniform(0.01, 0.5, size=(4, 5))
    return [
        DetectionFactors(idx, rng.normal(scale=3.0, size=(4, 3)), var[0, :4]),
        RangeFactors(idx, rng.uniform(1.0, 6.0, 4), var[1, :4]),
        ShareFactors(src, dst, rng.normal(scale=3.0, size=(5, 3)), var[2]),
        PairRangeFactors(src, dst, rng.uniform(1.0, 6.0, 5), var[3]),
    ]
