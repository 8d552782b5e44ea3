"""Log-space Sinkhorn with dustbins: marginals, dustbin behaviour, padding."""

from __future__ import annotations

import torch

from estimator.matching.sinkhorn import log_assignment, mutual_matches


def _plan(
    scores: torch.Tensor, rv: torch.Tensor, cv: torch.Tensor, alpha: float = 1.0
) -> torch.Tensor:
    return log_assignment(scores, torch.tensor(alpha), rv, cv, iters=200).exp()


def test_marginals_of_valid_rows_and_columns_are_one() -> None:
    g = torch.Generator().manual_seed(0)
    s = torch.randn(3, 5, 7, generator=g) * 3
    rv = torch.ones(3, 5, dtype=torch.bool)
    cv = torch.ones(3, 7, dtype=torch.bool)
    P = _plan(s, rv, cv)
    torch.testing.assert_close(P[:, :5, :].sum(2), torch.ones(3, 5), atol=1e-4, rtol=0)
    torch.testing.assert_close(P[:, :, :7].sum(1), torch.ones(3, 7), atol=1e-4, rtol=0)
    # the dustbins hold the rest: bin row n_cols, bin column n_rows, in total
    torch.testing.assert_close(P[:, 5, :].sum(1), torch.full((3,), 7.0), atol=1e-3, rtol=0)
    torch.testing.assert_close(P[:, :, 7].sum(1), torch.full((3,), 5.0), atol=1e-3, rtol=0)


def test_dustbin_absorbs_unmatched_rows_and_columns() -> None:
    # 3 priors, 3 detections: prior 0 <-> det 1 and prior 1 <-> det 0 score high, prior 2 and
    # detection 2 match nothing (a neighbour out of view, a fake)
    s = torch.full((1, 3, 3), -10.0)
    s[0, 0, 1] = s[0, 1, 0] = 8.0
    ones = torch.ones(1, 3, dtype=torch.bool)
    lp = log_assignment(s, torch.tensor(1.0), ones, ones, iters=100)
    P = lp.exp()[0]
    assert P[0, 1] > 0.9 and P[1, 0] > 0.9
    assert P[2, 3] > 0.9  # unmatched prior -> dustbin column
    assert P[3, 2] > 0.9  # fake detection -> dustbin row
    a, prob = mutual_matches(lp, ones, ones, threshold=0.6)
    assert a.tolist() == [[1, 0, -1]]
    assert prob[0, 0] > 0.9


def test_padding_does_not_change_the_plan() -> None:
    g = torch.Generator().manual_seed(1)
    s = torch.randn(1, 4, 5, generator=g) * 2
    P = _plan(s, torch.ones(1, 4, dtype=torch.bool), torch.ones(1, 5, dtype=torch.bool))
    pad = torch.randn(1, 6, 8, generator=g) * 2
    pad[:, :4, :5] = s
    rv = torch.tensor([[True] * 4 + [False] * 2])
    cv = torch.tensor([[True] * 5 + [False] * 3])
    Pp = _plan(pad, rv, cv)
    torch.testing.assert_close(Pp[0, :4, :5], P[0, :4, :5], atol=1e-5, rtol=0)
    torch.testing.assert_close(Pp[0, :4, 8], P[0, :4, 5], atol=1e-5, rtol=0)
    assert float(Pp[0, 4:6, :].sum()) < 1e-6 and float(Pp[0, :, 5:8].sum()) < 1e-6


def test_no_detections_sends_every_prior_to_the_dustbin() -> None:
    s = torch.zeros(2, 3, 0)
    rv = torch.ones(2, 3, dtype=torch.bool)
    cv = torch.zeros(2, 0, dtype=torch.bool)
    P = _plan(s, rv, cv)
    torch.testing.assert_close(P[:, :3, 0], torch.ones(2, 3), atol=1e-5, rtol=0)
    a, _ = mutual_matches(P.log(), rv, cv, 0.6)
    assert (a == -1).all()
