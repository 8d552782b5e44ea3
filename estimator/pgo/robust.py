"""The robust loss of the PGO: Huber on the measurement rows, as scipy's least_squares
sees it (the loss callable, its step model, the IRLS row weights of the posterior)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from estimator.pgo.graph import PgoConfig

EPS = float(np.finfo(float).eps)  # the floor scipy puts under a robust row scale

Loss = Callable[[np.ndarray], np.ndarray]  # scipy's loss callable: z = r^2 (m,) -> rho (3, m)


def masked_huber(mask: np.ndarray, delta: float, curvature: float = 0.0) -> Loss:
    """scipy loss callable: Huber (threshold delta on the whitened residual) where mask is True.

    mask: (m,) bool, residuals to robustify. The callable maps z = r^2 (m,) to rho (3, m).
    curvature: the fraction of Huber's second derivative rho'' = -delta / (2 z^1.5) that is
    reported beyond delta, in [0, 1).

    scipy models each step with every Jacobian row scaled by sqrt(rho' + 2 rho'' z), which
    is sqrt((1 - curvature) rho') beyond delta:

    - curvature 0 (rho'' reported as 0, as Ceres does for concave losses): the rows are
      scaled by sqrt(rho'), the IRLS weights. Every step is a reweighted Gauss-Newton step,
      and the iterations converge linearly as the weights settle.
    - curvature 1 (the exact rho''): residuals beyond delta carry no curvature at all, so
      steps from a far prior are slow to converge (measured: 7.3 evaluations on the
      16-drone graphs, against 4.4 with 0).
    - in between, a Newton model of Huber's cost with part of the IRLS curvature kept
      (measured on the 16-drone graphs, docs/performance.md).

    The posterior covariance always uses the IRLS weights (see :func:`irls_rows`),
    whatever the curvature, so it has no jump at delta.
    """
    if not 0.0 <= curvature < 1.0:
        raise ValueError(f"huber curvature {curvature} outside [0, 1)")

    def loss(z: np.ndarray) -> np.ndarray:
        rho = np.empty((3, z.size))
        rho[0], rho[1], rho[2] = z, 1.0, 0.0
        out = mask & (z > delta * delta)
        zo = z[out]
        sz = np.sqrt(zo)
        rho[0, out] = 2.0 * delta * sz - delta * delta
        rho[1, out] = delta / sz
        if curvature:
            rho[2, out] = -curvature * 0.5 * delta / (zo * sz)
        return rho

    return loss


def irls_rows(J: np.ndarray, r: np.ndarray, mask: np.ndarray, config: PgoConfig) -> np.ndarray:
    """The Jacobian (m, n) with IRLS rows, sqrt(rho'(r^2)) J, from scipy's final ``res.jac``.

    scipy scales each row by sqrt(rho' + 2 rho'' z) (:func:`masked_huber`), which is
    sqrt((1 - curvature) rho') beyond delta and 1 within: so the rows beyond delta (at the
    final residuals r (m,), robust ones per mask (m,)) are divided by sqrt(1 - curvature).
    J is scaled in place; with curvature 0 it is returned as it is.
    """
    c, d = config.huber_curvature, config.huber_delta
    if c and config.robust:
        J[mask & (r * r > d * d)] /= np.sqrt(1.0 - c)
    return J


def newton_step(r: np.ndarray, J: np.ndarray, huber: Loss | None) -> np.ndarray:
    """The Gauss-Newton step (n,) for residuals r (m,) with Jacobian J (m, n) under the
    loss, in scipy's model of it: rows and residuals scaled as least_squares scales them
    (sqrt(rho' + 2 rho'' z) and rho' / that, z = r^2). Zeros if the system is singular."""
    if huber is not None:
        rho = huber(r * r)
        scale = np.sqrt(np.maximum(rho[1] + 2.0 * rho[2] * r * r, EPS))
        J, r = scale[:, None] * J, rho[1] / scale * r
    try:
        step: np.ndarray = -np.linalg.solve(J.T @ J, J.T @ r)
    except np.linalg.LinAlgError:
        return np.zeros(J.shape[1])
    return step


def robust_cost(r: np.ndarray, huber: Loss | None) -> tuple[float, np.ndarray]:
    """The cost 0.5 sum rho(r^2) of residuals r (m,) and the IRLS row weights
    sqrt(rho'(r^2)) (m,); without a loss, 0.5 |r|^2 and ones."""
    if huber is None:
        return 0.5 * float(r @ r), np.ones(r.size)
    rho = huber(r * r)
    return 0.5 * float(np.sum(rho[0])), np.sqrt(rho[1])
