"""Dense linear algebra of the PGO: Cholesky with a ridge, triangular inverses, the
whitening M = L^-T and the posterior covariance inv(J^T J)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import LinAlgError, cholesky, lapack, solve_triangular

from estimator.propagation import diagonal_blocks

Posterior = tuple[np.ndarray, np.ndarray | None]  # blocks (P, 6, 6), joint (6P, 6P) or None


def posterior(J: np.ndarray, p: int, M: np.ndarray | None = None, joint: bool = False) -> Posterior:
    """The first p 6 x 6 diagonal blocks of inv(J^T J) (p, 6, 6) and, with ``joint``, its
    whole (6p, 6p) leading part; Cholesky, pseudo-inverse fallback.

    J: (m, n >= 6p). With M (n, n), J is the Jacobian in y (x = x0 + M y) and the result
    is the covariance of x, M inv(J^T J) M^T.
    """
    return posterior_from_information(J.T @ J, p, joint, M)


def posterior_from_information(
    H: np.ndarray, p: int, joint: bool = False, M: np.ndarray | None = None
) -> Posterior:
    """:func:`posterior` from the information H = J^T J (n, n) itself."""
    n = H.shape[0]
    Mt = np.eye(n) if M is None else M.T
    try:
        # inv(H) = K^-T K^-1 with H = K K^T, so the covariance of x is G^T G, G = K^-1 M^T
        K = cholesky(H, lower=True)
        G = (lower_inverse(K) if M is None else solve_triangular(K, Mt, lower=True))[:, : 6 * p]
        if joint:
            C = G.T @ G
            return diagonal_blocks(C), C
        Gb = G.reshape(n, p, 6)
        out: np.ndarray = np.einsum("kpi,kpj->pij", Gb, Gb)
        return out, None
    except LinAlgError:
        C = (Mt.T @ np.linalg.pinv(H) @ Mt)[: 6 * p, : 6 * p]
        return diagonal_blocks(C), C if joint else None


def cholesky_ridge(H: np.ndarray) -> np.ndarray:
    """Lower L with L L^T = H (n, n), plus a tiny ridge if H is singular; the identity if
    even that fails."""
    n = H.shape[0]
    ridge = 0.0
    for _ in range(8):
        try:
            out: np.ndarray = cholesky(H + ridge * np.eye(n), lower=True)
            return out
        except LinAlgError:
            ridge = max(1e-9 * float(np.trace(H)) / n, 10.0 * ridge)
    return np.eye(n)


def lower_inverse(L: np.ndarray) -> np.ndarray:
    """L^-1 of a lower-triangular L (n, n), itself lower triangular."""
    inv, info = lapack.dtrtri(L, lower=1)
    if info != 0:
        raise LinAlgError(f"dtrtri failed with info {info}")
    out: np.ndarray = inv
    return out


def inverse_transpose(L: np.ndarray) -> np.ndarray:
    """L^-T of a lower-triangular L (n, n)."""
    return lower_inverse(L).T


def whitening(H: np.ndarray) -> np.ndarray:
    """M = L^-T for H = L L^T (n, n), so M^T H M = I; a tiny ridge if H is singular."""
    return inverse_transpose(cholesky_ridge(H))
