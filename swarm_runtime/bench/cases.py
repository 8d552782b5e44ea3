"""Matching cases: one observer frame's detections, priors and each matcher's matches.

The frames come from a lockstep in-process run with the learned matcher and the PGO in
the loop (:func:`swarm_runtime.training.data.lockstep_front_ends`). Every front end is
then applied to the same :class:`~estimator.matching.base.MatchInput` (same priors, same
detections), so the cases compare matchers, not closed loops. Up to three cases, as in the
paper's figure: (A) learned right where simple@0.99 rejects, (B) simple@0.9 matches wrongly
where learned does not, (C) the frame with the most learned errors.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from estimator.matching import MatchResult, build_matcher, parse_matcher_spec
from swarm_runtime.bench.plan import FRONT_ENDS
from swarm_runtime.scenario import Scenario

CASES_FILE = "cases.json"


@dataclass(frozen=True)
class MatchCase:
    """One observer frame and every front end's answer on it.

    prior_ids: (P,) neighbour ids. prior_t: (P, 3) prior positions [m; observer body
    frame]. prior_var: (P,) prior variances [m^2]. bearings: (D, 3) unit detection
    bearings [-; observer body frame]. labels: (D,) index of each detection's true
    neighbour among the priors, -1 = fake. truth: (P, 3) true positions [m; observer body
    frame]. assignment[m]: (P,) detection index chosen by matcher m, -1 = none.
    variance[m]: (P,) its position variance [m^2].
    """

    title: str
    frame: int
    drone: int
    prior_ids: np.ndarray
    prior_t: np.ndarray
    prior_var: np.ndarray
    bearings: np.ndarray
    labels: np.ndarray
    truth: np.ndarray
    assignment: dict[str, np.ndarray]
    variance: dict[str, np.ndarray]


@dataclass(frozen=True)
class CaseRequest:
    """Worker input: the scenario to search, where to write, and the file's identity."""

    scenario: Scenario
    path: Path
    identity: dict[str, Any]


def errors(assignment: np.ndarray, labels: np.ndarray) -> tuple[int, int]:
    """(false positives, false negatives) of one frame's assignment.

    assignment: (P,) detection index per prior, -1 = none. labels: (D,) true prior index
    of each detection, -1 = fake.
    """
    p = np.arange(assignment.shape[0])
    matched = assignment >= 0
    correct = np.zeros(p.size, dtype=bool)
    correct[matched] = labels[assignment[matched]] == p[matched]
    wrong = np.count_nonzero(matched & ~correct)
    return int(wrong), int(np.count_nonzero(np.isin(p, labels) & ~correct))


def _pick(
    cases: list[MatchCase], candidates: Sequence[tuple[tuple[int, ...], MatchCase]], title: str
) -> None:
    """Append the best-keyed candidate not already chosen (same frame and drone)."""
    taken = {(c.frame, c.drone) for c in cases}
    free = [(k, c) for k, c in candidates if (c.frame, c.drone) not in taken]
    if free:
        best = max(free, key=lambda kc: kc[0])[1]
        cases.append(replace(best, title=title))


def select_cases(all_cases: list[MatchCase]) -> list[MatchCase]:
    """Up to three representative cases (A, B, C above); at least one if any exist."""
    a, b, c = [], [], []
    for case in all_cases:
        err = {m: errors(case.assignment[m], case.labels) for m in FRONT_ENDS}
        lfp, lfn = err["learned"]
        d, fakes = case.labels.size, int(np.count_nonzero(case.labels < 0))
        if lfp == lfn == 0 and err["simple@0.99"][1] > 0:
            a.append(((err["simple@0.99"][1], d), case))
        if err["simple@0.9"][0] > 0 and lfp == 0:
            b.append(((err["simple@0.9"][0], fakes, d), case))
        if lfp + lfn > 0:
            c.append(((lfp + lfn, d), case))
    out: list[MatchCase] = []
    _pick(out, a, "A: learned right, simple@0.99 rejects")
    _pick(out, b, "B: simple@0.9 matches wrongly")
    _pick(out, c, "C: the learned matcher's hardest frame")
    if not out and all_cases:
        _pick(out, [((cs.labels.size,), cs) for cs in all_cases], "the frame with most detections")
    return out


def find_cases(scenario: Scenario) -> list[MatchCase]:
    """Run ``scenario`` (its matcher in the loop, PGO on); return the selected cases."""
    from swarm_runtime.training.data import lockstep_front_ends

    matchers = {m: build_matcher(parse_matcher_spec(m)) for m in FRONT_ENDS}
    found = []
    for rec in lockstep_front_ends(scenario, lambda: build_matcher(scenario.matcher)):
        if rec.inp.n_detections == 0:
            continue
        res: dict[str, MatchResult] = {m: mt.match(rec.inp) for m, mt in matchers.items()}
        assert rec.inp.prior_var is not None  # LocalEstimator.predict always passes it
        found.append(
            MatchCase(
                "",
                rec.frame,
                rec.drone,
                rec.inp.prior_ids,
                rec.inp.prior_t,
                rec.inp.prior_var,
                rec.inp.bearings,
                rec.labels,
                rec.truth,
                {m: r.assignment for m, r in res.items()},
                {m: r.variance for m, r in res.items()},
            )
        )
    return select_cases(found)


def write_cases(request: CaseRequest) -> Path:
    """Find the cases and write them as JSON (worker process entry point)."""
    cases = find_cases(request.scenario)
    doc = {"identity": request.identity, "cases": [_to_json(c) for c in cases]}
    request.path.parent.mkdir(parents=True, exist_ok=True)
    tmp = request.path.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc) + "\n", encoding="utf-8")
    tmp.replace(request.path)
    return request.path


def read_cases(path: Path) -> tuple[dict[str, Any], list[MatchCase]]:
    """(identity, cases) of a file written by :func:`write_cases`."""
    doc = json.loads(path.read_text(encoding="utf-8"))
    return doc["identity"], [_from_json(c) for c in doc["cases"]]


def _to_json(case: MatchCase) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in MatchCase.__dataclass_fields__:
        value = getattr(case, name)
        if isinstance(value, dict):
            value = {k: np.asarray(v).tolist() for k, v in value.items()}
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        out[name] = value
    return out


def _from_json(d: dict[str, Any]) -> MatchCase:
    arr = {
        k: np.asarray(d[k], dtype=float).reshape(-1, 3) for k in ("prior_t", "bearings", "truth")
    }
    return MatchCase(
        title=d["title"],
        frame=int(d["frame"]),
        drone=int(d["drone"]),
        prior_ids=np.asarray(d["prior_ids"], dtype=np.int64),
        prior_var=np.asarray(d["prior_var"], dtype=float),
        labels=np.asarray(d["labels"], dtype=np.int64),
        assignment={k: np.asarray(v, dtype=np.int64) for k, v in d["assignment"].items()},
        variance={k: np.asarray(v, dtype=float) for k, v in d["variance"].items()},
        **arr,
    )
