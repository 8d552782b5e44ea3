"""Log-space Sinkhorn optimal transport with a dustbin (torch; the training path).

Shapes: B frames, P prior rows, D detection columns. Padded rows/columns are masked out
and carry no mass. The augmented matrix has one extra dustbin row and column whose
scores are one learnable scalar. Row i < P of the result sums to 1 (its mass splits
between the detections and the dustbin); column j < D likewise.
The numpy inference path (:mod:`estimator.matching.learned`) computes the same plan.
"""

from __future__ import annotations

import torch

NEG = -1e4  # finite "minus infinity" of masked scores and log-masses


def augment(
    scores: torch.Tensor, bin_score: torch.Tensor, row_valid: torch.Tensor, col_valid: torch.Tensor
) -> torch.Tensor:
    """(B, P, D) scores -> (B, P+1, D+1) with the dustbin row/column; masked entries NEG.

    The bin-bin entry keeps the bin score: it takes the mass the bins do not spend.

    row_valid: (B, P) bool; col_valid: (B, D) bool; bin_score: () learnable scalar.
    """
    b, p, d = scores.shape
    rv = torch.cat([row_valid, torch.ones(b, 1, dtype=torch.bool)], 1)
    cv = torch.cat([col_valid, torch.ones(b, 1, dtype=torch.bool)], 1)
    out = torch.cat([scores, bin_score.expand(b, p, 1)], 2)
    out = torch.cat([out, bin_score.expand(b, 1, d + 1)], 1)
    keep = rv[:, :, None] & cv[:, None, :]
    return torch.where(keep, out, torch.full_like(out, NEG))


def marginals(
    row_valid: torch.Tensor, col_valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Log row masses (B, P+1), log column masses (B, D+1) and log norm (B,).

    Valid rows/columns have mass 1, the dustbin row has mass n_valid_columns and the
    dustbin column n_valid_rows; everything is divided by n_rows + n_cols.
    """
    n_r = row_valid.sum(1).to(torch.float32)
    n_c = col_valid.sum(1).to(torch.float32)
    norm = -torch.log(torch.clamp(n_r + n_c, min=1.0))

    def log_mass(valid: torch.Tensor, n_bin: torch.Tensor) -> torch.Tensor:
        real = torch.where(valid, torch.zeros_like(valid, dtype=torch.float32), NEG)
        bin_ = torch.where(n_bin > 0, torch.log(torch.clamp(n_bin, min=1.0)), NEG)
        return torch.cat([real, bin_[:, None]], 1) + norm[:, None]

    return log_mass(row_valid, n_c), log_mass(col_valid, n_r), norm


def log_sinkhorn(
    log_k: torch.Tensor, log_mu: torch.Tensor, log_nu: torch.Tensor, iters: int
) -> torch.Tensor:
    """Entropic OT in log space: log plan (B, R, C) with row sums mu, column sums nu.

    log_k: (B, R, C) scores; log_mu: (B, R); log_nu: (B, C).
    """
    u = torch.zeros_like(log_mu)
    v = torch.zeros_like(log_nu)
    for _ in range(iters):
        u = log_mu - torch.logsumexp(log_k + v[:, None, :], dim=2)
        v = log_nu - torch.logsumexp(log_k + u[:, :, None], dim=1)
    return log_k + u[:, :, None] + v[:, None, :]


def log_assignment(
    scores: torch.Tensor,
    bin_score: torch.Tensor,
    row_valid: torch.Tensor,
    col_valid: torch.Tensor,
    iters: int,
) -> torch.Tensor:
    """(B, P+1, D+1) log match probabilities (the plan scaled so valid rows sum to 1)."""
    log_k = augment(scores, bin_score, row_valid, col_valid)
    log_mu, log_nu, norm = marginals(row_valid, col_valid)
    return log_sinkhorn(log_k, log_mu, log_nu, iters) - norm[:, None, None]


def mutual_matches(
    log_p: torch.Tensor, row_valid: torch.Tensor, col_valid: torch.Tensor, threshold: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per prior row: (B, P) detection index (-1 = none) and (B, P) its probability.

    A match is kept iff the prior and the detection are each other's best (dustbins
    excluded) and its probability exceeds ``threshold``.
    """
    core = log_p[:, :-1, :-1]
    b, p, d = core.shape
    if p == 0 or d == 0:
        return torch.full((b, p), -1, dtype=torch.long), torch.zeros(b, p)
    best_val, best_j = core.max(dim=2)
    best_i = core.argmax(dim=1)  # (B, D)
    mutual = torch.gather(best_i, 1, best_j) == torch.arange(p)[None, :]
    prob = best_val.exp()
    ok = mutual & (prob > threshold) & row_valid & torch.gather(col_valid, 1, best_j)
    return torch.where(ok, best_j, torch.full_like(best_j, -1)), prob
