"""The bench's tables, from the runs' metrics.json (written by swarm_runtime.report).

Every figure here is read from a run's ``metrics.json``; nothing is recomputed. A cell is
the mean over seeds, with the sample standard deviation (ddof = 1) when there are two or
more seeds, and ``n/a`` when no run of it finished. The PGO reduction is
``1 - mean RPE with PGO / mean RPE without``, over the same seeds.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_runtime.bench.plan import FRONT_ENDS, METHODS, Job, Method, Scene


@dataclass(frozen=True)
class RunRecord:
    """One finished run's figures (from its metrics.json); match figures None for PVO."""

    scene: str
    drones: int
    method: str
    seed: int
    rpe_rmse_m: float
    precision: float | None
    recall: float | None
    f1: float | None
    wall_s: float | None


@dataclass(frozen=True)
class Stat:
    """Mean and sample std (nan below two values) of n values."""

    mean: float
    std: float
    n: int

    def text(self, digits: int = 3) -> str:
        if self.n == 0:
            return "n/a"
        if self.n == 1:
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {self.std:.{digits}f}"


def stat(values: Iterable[float | None]) -> Stat:
    """Stat of the finite values (None and nan are left out)."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return Stat(math.nan, math.nan, 0)
    return Stat(float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan, int(v.size))


@dataclass(frozen=True)
class Table:
    """A table twice: Markdown cells (text) and CSV rows (numbers, one header)."""

    name: str
    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    csv_header: tuple[str, ...]
    csv_rows: tuple[tuple[object, ...], ...]
    note: str = ""

    def markdown(self) -> str:
        lines = [f"### {self.title}", ""]
        lines.append("| " + " | ".join(self.header) + " |")
        lines.append("|" + "---|" * len(self.header))
        lines += ["| " + " | ".join(r) + " |" for r in self.rows]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines) + "\n"


def load_records(jobs: Sequence[Job]) -> list[RunRecord]:
    """The records of the jobs that finished (metrics.json present)."""
    out = []
    for job in jobs:
        path = job.run_dir / "metrics.json"
        if not path.is_file():
            continue
        m = json.loads(path.read_text(encoding="utf-8"))
        match = m.get("match") or {}
        out.append(
            RunRecord(
                job.scene.name,
                int(m["drones"]),
                job.method.key,
                job.seed,
                m["rpe_rmse_m"] if m["rpe_rmse_m"] is not None else math.nan,
                match.get("precision"),
                match.get("recall"),
                match.get("f1"),
                m.get("wall_s"),
            )
        )
    return out


def _select(records: Sequence[RunRecord], scene: str, method: str) -> list[RunRecord]:
    return [r for r in records if r.scene == scene and r.method == method]


def _csv_stat(s: Stat) -> tuple[object, ...]:
    """CSV cells of a Stat, under the header :func:`_cols`."""
    return (_num(s.mean), _num(s.std), s.n)


def _cols(prefix: str) -> tuple[str, ...]:
    return (f"{prefix}_mean", f"{prefix}_std", f"{prefix}_n")


def _num(x: float) -> object:
    return "" if not math.isfinite(x) else round(x, 6)


def rpe_table(records: Sequence[RunRecord], scenes: Sequence[Scene]) -> Table:
    """RPE RMSE [m] per method (rows) and scene (columns)."""
    rows, csv_rows = [], []
    for method in METHODS:
        cells = [method.label]
        for scene in scenes:
            s = stat(r.rpe_rmse_m for r in _select(records, scene.name, method.key))
            cells.append(s.text())
            csv_rows.append((scene.name, method.key, *_csv_stat(s)))
        rows.append(tuple(cells))
    return Table(
        "rpe",
        "RPE RMSE [m] (mean ± std over seeds)",
        ("method", *(s.name for s in scenes)),
        tuple(rows),
        ("scene", "method", *_cols("rpe_m")),
        tuple(csv_rows),
    )


def match_table(records: Sequence[RunRecord], scenes: Sequence[Scene]) -> Table:
    """Match precision / recall / F1 of each front end with PGO, per scene; the best mean
    F1 of a scene in bold."""
    rows, csv_rows = [], []
    for scene in scenes:
        stats = {}
        for fe in FRONT_ENDS:
            sel = _select(records, scene.name, Method(fe, True).key)
            stats[fe] = [stat(getattr(r, k) for r in sel) for k in ("precision", "recall", "f1")]
        f1s = {fe: s[2].mean for fe, s in stats.items() if s[2].n}
        best = max(f1s, key=lambda k: f1s[k]) if f1s else None
        for fe, (p, r, f) in stats.items():
            f1 = f"**{f.text()}**" if fe == best else f.text()
            rows.append((scene.name, fe, p.text(), r.text(), f1))
            csv_rows.append((scene.name, fe, *_csv_stat(p), *_csv_stat(r), *_csv_stat(f)))
    return Table(
        "match",
        "Match precision / recall / F1 (front end + PGO; mean ± std over seeds)",
        ("scene", "front end", "precision", "recall", "F1"),
        tuple(rows),
        ("scene", "front_end", *_cols("precision"), *_cols("recall"), *_cols("f1")),
        tuple(csv_rows),
    )


def reduction(without: Stat, with_pgo: Stat) -> float:
    """1 - with / without of the means (nan when either is missing or without is 0)."""
    if without.n == 0 or with_pgo.n == 0 or without.mean == 0.0:
        return math.nan
    return 1.0 - with_pgo.mean / without.mean


def pgo_table(records: Sequence[RunRecord], scenes: Sequence[Scene]) -> Table:
    """RPE without and with the PGO per front end and scene, and the relative reduction."""
    rows, csv_rows = [], []
    for fe in FRONT_ENDS:
        for scene in scenes:
            off, on = (
                stat(r.rpe_rmse_m for r in _select(records, scene.name, Method(fe, p).key))
                for p in (False, True)
            )
            red = reduction(off, on)
            text = "n/a" if math.isnan(red) else f"{100.0 * red:.1f}%"
            rows.append((fe, scene.name, off.text(), on.text(), text))
            csv_rows.append((fe, scene.name, *_csv_stat(off), *_csv_stat(on), _num(red)))
    return Table(
        "pgo_ablation",
        "PGO ablation: RPE RMSE [m] without and with the PGO",
        ("front end", "scene", "no PGO", "PGO", "reduction"),
        tuple(rows),
        ("front_end", "scene", *_cols("rpe_nopgo_m"), *_cols("rpe_pgo_m"), "reduction"),
        tuple(csv_rows),
        "reduction = 1 - mean RPE with PGO / mean RPE without PGO (same seeds).",
    )


def robot_count_table(records: Sequence[RunRecord], scenes: Sequence[Scene], note: str) -> Table:
    """RPE and F1 of every front end with PGO against the formation size (forest scenes).

    A model trained on one drone count (``swarm bench --count-model``, method keys such as
    ``learned-d8+pgo``) gets its own columns after the installed front ends.
    """
    count_models = sorted(
        {r.method.removesuffix("+pgo") for r in records if r.method.startswith("learned-")}
    )
    fronts = (*FRONT_ENDS, *count_models)
    rows, csv_rows = [], []
    for scene in sorted((s for s in scenes if s.drones), key=lambda s: s.drones or 0):
        sel = {fe: _select(records, scene.name, f"{fe}+pgo") for fe in fronts}
        rpe = [stat(r.rpe_rmse_m for r in sel[fe]) for fe in fronts]
        f1 = [stat(r.f1 for r in sel[fe]) for fe in fronts]
        rows.append((str(scene.drones), scene.name, *(s.text() for s in rpe + f1)))
        for fe, r, f in zip(fronts, rpe, f1, strict=True):
            csv_rows.append((scene.drones, scene.name, fe, *_csv_stat(r), *_csv_stat(f)))
    return Table(
        "robot_count",
        "Robot count: RPE RMSE [m] and match F1 of each front end + PGO (forest world)",
        (
            "drones",
            "scene",
            *(f"RPE {fe}" for fe in fronts),
            *(f"F1 {fe}" for fe in fronts),
        ),
        tuple(rows),
        ("drones", "scene", "front_end", *_cols("rpe_m"), *_cols("f1")),
        tuple(csv_rows),
        note,
    )


RUN_FIELDS = ("scene", "drones", "method", "seed", "rpe_rmse_m", "precision", "recall", "f1")


def write_runs_csv(records: Sequence[RunRecord], path: Path) -> Path:
    """Every finished run, one row each (blank where a figure is undefined)."""
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow((*RUN_FIELDS, "wall_s"))
        for r in records:
            w.writerow(
                ["" if getattr(r, k) is None else getattr(r, k) for k in (*RUN_FIELDS, "wall_s")]
            )
    return path


def write_tables(tables: Sequence[Table], out: Path, preamble: str) -> tuple[Path, ...]:
    """``<name>.csv`` per table and ``tables.md`` (the preamble, then every table)."""
    paths = []
    for t in tables:
        path = out / f"{t.name}.csv"
        with path.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(t.csv_header)
            w.writerows(t.csv_rows)
        paths.append(path)
    md = out / "tables.md"
    body = "\n".join(t.markdown() for t in tables)
    md.write_text(preamble + "\n" + body, encoding="utf-8")
    return (*paths, md)
