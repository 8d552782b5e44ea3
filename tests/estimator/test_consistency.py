"""A share's disagreement with this drone's own estimates: one share alone, and several in
one pass (the same medians, nan for a share without targets)."""

from __future__ import annotations

import numpy as np

from estimator.consistency import share_disagreement, share_disagreements
from estimator.geometry import pose_from_rotvec


def _priors(rng: np.random.Generator, p: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    T = pose_from_rotvec(rng.normal(scale=0.3, size=(p, 3)), rng.normal(scale=5.0, size=(p, 3)))
    return T, rng.uniform(0.01, 0.2, p), rng.uniform(1e-4, 1e-2, p)


def _direct(T, var_t, var_r, src, dst, z, var_z) -> float:  # type: ignore[no-untyped-def]
    out = []
    for k, v in enumerate(dst):
        t_k, var_k = (np.zeros(3), 0.0) if v < 0 else (T[v, :3, 3], var_t[v])
        diff = t_k - T[src, :3, 3]
        u = T[src, :3, :3].T @ diff
        s2 = var_z[k] + var_k + var_t[src] + var_r[src] * diff @ diff
        out.append(np.linalg.norm(z[k] - u) / np.sqrt(s2))
    return float(np.median(out))


def test_one_share_is_the_median_of_its_targets_normalized_errors() -> None:
    rng = np.random.default_rng(0)
    T, var_t, var_r = _priors(rng, 6)
    dst = np.array([0, 2, -1, 4])
    z, var_z = rng.normal(size=(4, 3)), rng.uniform(0.01, 0.1, 4)
    got = share_disagreement(T, var_t, var_r, 3, dst, z, var_z)
    assert np.isclose(got, _direct(T, var_t, var_r, 3, dst, z, var_z))
    assert np.isnan(share_disagreement(T, var_t, var_r, 3, np.zeros(0, int), z[:0], var_z[:0]))


def test_several_shares_in_one_pass_give_each_its_own_median() -> None:
    rng = np.random.default_rng(1)
    T, var_t, var_r = _priors(rng, 8)
    shares = [
        (1, np.array([0, 2, 5])),
        (4, np.array([-1, 0])),
        (6, np.zeros(0, int)),
        (2, np.array([7])),
    ]
    zs = [rng.normal(size=(len(d), 3)) for _, d in shares]
    vs = [rng.uniform(0.01, 0.1, len(d)) for _, d in shares]
    n = [len(d) for _, d in shares]
    got = share_disagreements(
        T,
        var_t,
        var_r,
        np.repeat([s for s, _ in shares], n),
        np.concatenate([d for _, d in shares]),
        np.concatenate(zs),
        np.concatenate(vs),
        np.repeat(np.arange(len(shares)), n),
        len(shares),
    )
    for g, ((src, dst), z, v) in enumerate(zip(shares, zs, vs, strict=True)):
        if len(dst) == 0:
            assert np.isnan(got[g])
        else:
            assert np.isclose(got[g], _direct(T, var_t, var_r, src, dst, z, v))
