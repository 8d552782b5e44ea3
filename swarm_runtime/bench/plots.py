"""The bench's figures (PNG), drawn on matplotlib ``Figure`` objects without pyplot.

Per-pair errors come from the runs' ``estimates.csv`` through the report's loader and the
estimator's metrics (:func:`swarm_runtime.report.load_run`,
:func:`swarm_runtime.report.metrics.estimate_errors`, :func:`estimator.metrics.grouped_rmse`), the
same code that writes each run's ``plots/rpe_pairs.png``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from estimator.metrics import grouped_rmse, rmse
from swarm_runtime.bench.cases import MatchCase
from swarm_runtime.bench.plan import FRONT_ENDS
from swarm_runtime.report import RunData, load_run
from swarm_runtime.report.metrics import estimate_errors
from swarm_runtime.report.plots import drone_colour, save_png
from swarm_runtime.scenario import Scenario
from swarm_runtime.scenario.formation import formation_poses_w, frame_times_s
from swarm_runtime.world import World


def pair_rmse(data: RunData) -> tuple[np.ndarray, float]:
    """(N, N) RPE RMSE of each observer (row) - target (column) pair [m], nan on the
    diagonal and for pairs without rows; and the run's overall RPE RMSE [m]."""
    est, n = data.estimates, data.info.drones
    errors = estimate_errors(est)
    key = est["observer"].astype(np.int64) * n + est["target"].astype(np.int64)
    keys, per = grouped_rmse(errors, key)
    grid = np.full(n * n, np.nan)
    grid[keys] = per
    return grid.reshape(n, n), rmse(errors)


def pair_values(run_dirs: Sequence[Path]) -> np.ndarray:
    """(K,) per-pair RPE RMSE [m] of every off-diagonal pair of every run, pooled."""
    grids = [pair_rmse(load_run(d))[0] for d in run_dirs]
    vals = [g[~np.eye(g.shape[0], dtype=bool)] for g in grids]
    flat = np.concatenate(vals) if vals else np.zeros(0)
    return flat[np.isfinite(flat)]


def plot_heatmaps(runs: Mapping[str, Path], scene: str, path: Path) -> Path:
    """One per-pair RPE heat map per method (label -> run dir), one log colour scale."""
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    grids = {label: pair_rmse(load_run(d)) for label, d in runs.items()}
    finite = np.concatenate([g[np.isfinite(g)] for g, _ in grids.values()] + [np.ones(1)])
    norm = LogNorm(vmin=max(float(finite.min()), 1e-3), vmax=max(float(finite.max()), 1e-2))
    cols = min(4, max(1, len(grids)))
    rows = max(1, math.ceil(len(grids) / cols))
    fig = Figure(figsize=(3.4 * cols + 1.0, 3.2 * rows + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    im = None
    for ax, (label, (grid, overall)) in zip(axes, grids.items(), strict=False):
        im = ax.imshow(grid, cmap="viridis", norm=norm, origin="upper")
        ax.set_title(f"{label}\nRPE {overall:.3f} m", fontsize=9)
        ax.set_xlabel("target drone")
        ax.set_ylabel("observer drone")
    for ax in axes[len(grids) :]:
        ax.set_axis_off()
    if im is not None:
        fig.colorbar(im, ax=list(axes), label="RPE RMSE per pair [m] (log scale)")
    fig.suptitle(f"Per-pair RPE, {scene} (seed of the scenario file)")
    return save_png(fig, path)


def world_tracks(
    scenario: Scenario, data: RunData, observer: int = 0
) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Per target j: ((F, 2) estimated, (F, 2) true) x-y positions [m; W] as drone
    ``observer`` sees them, its relative estimates t_0_j placed on its true pose."""
    est = data.estimates
    T_W = formation_poses_w(scenario, frame_times_s(scenario))  # (F, N, 4, 4)
    out = {}
    rows = est["observer"] == observer
    for j in np.unique(est["target"][rows]).astype(np.int64):
        sel = rows & (est["target"] == j)
        order = np.argsort(est["frame"][sel], kind="stable")
        frames = est["frame"][sel][order].astype(np.int64)
        T0 = T_W[frames, observer]
        tracks = []
        for prefix in ("est", "true"):
            t = np.stack([est[f"{prefix}_{a}"][sel][order] for a in "xyz"], axis=1)
            tracks.append((np.einsum("fij,fj->fi", T0[:, :3, :3], t) + T0[:, :3, 3])[:, :2])
        out[int(j)] = (tracks[0], tracks[1])
    return out


def plot_trajectories(scenario: Scenario, runs: Mapping[str, Path], path: Path) -> Path:
    """Estimated (dashed) and true (solid) tracks of the other drones seen from drone 0,
    one panel per method (label -> run dir), trees in grey."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    trees = World(scenario).obstacles
    fig = Figure(figsize=(12.0, 3.6 * len(runs) + 0.5), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(runs), 1, squeeze=False)).ravel()
    for ax, (label, run_dir) in zip(axes, runs.items(), strict=True):
        data = load_run(run_dir)
        tracks = world_tracks(scenario, data)
        for x, y, r, _h in trees:
            ax.add_patch(Circle((x, y), r, color="0.8", lw=0))
        for j, (e, t) in tracks.items():
            ax.plot(t[:, 0], t[:, 1], "-", color=drone_colour(j), lw=1.2, label=f"drone {j}")
            ax.plot(e[:, 0], e[:, 1], "--", color=drone_colour(j), lw=0.9)
        lim = np.concatenate([t for _, t in tracks.values()] + [np.zeros((1, 2))])
        ax.set_xlim(lim[:, 0].min() - 3.0, lim[:, 0].max() + 3.0)
        ax.set_ylim(lim[:, 1].min() - 3.0, lim[:, 1].max() + 3.0)
        ax.set_aspect("equal")
        ax.set_title(f"{label}: RPE {rmse(estimate_errors(data.estimates)):.3f} m", fontsize=9)
        ax.set_xlabel("x [m; world]")
        ax.set_ylabel("y [m; world]")
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle(
        f"{scenario.name}: other drones seen from drone 0 (solid true, dashed estimated, "
        "placed on drone 0's true pose)"
    )
    return save_png(fig, path)


def plot_robot_count(values: Mapping[tuple[int, str], np.ndarray], path: Path) -> Path:
    """Box plot of per-pair RPE [m] against drone count, one box per front end.

    values: (drones, front end) -> (K,) per-pair RPE RMSE pooled over seeds [m].
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    counts = sorted({n for n, _ in values})
    fes = [fe for fe in FRONT_ENDS if any(k[1] == fe for k in values)]
    fig = Figure(figsize=(7.5, 4.5), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / max(1, len(fes))
    for k, fe in enumerate(fes):
        pos = [i + (k - (len(fes) - 1) / 2) * width for i in range(len(counts))]
        data = [values.get((n, fe), np.zeros(0)) for n in counts]
        box = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True, sym=".")
        for patch in box["boxes"]:
            patch.set_facecolor(drone_colour(2 * k))
    ax.set_xticks(range(len(counts)), [str(n) for n in counts])
    ax.set_xlabel("drones")
    ax.set_ylabel("RPE RMSE per observer-target pair [m]")
    ax.set_yscale("log")
    ax.legend(
        handles=[Patch(color=drone_colour(2 * k), label=f"{fe} + PGO") for k, fe in enumerate(fes)],
        fontsize=8,
    )
    ax.set_title("Per-pair RPE against robot count (forest world, all seeds)", fontsize=9)
    return save_png(fig, path)


def _az_el(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K,) azimuth and (K,) elevation [deg] of (K, 3) directions [body frame]."""
    v = v.reshape(-1, 3)
    az = np.degrees(np.arctan2(v[:, 1], v[:, 0]))
    el = np.degrees(np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1])))
    return az, el


def _draw_case(ax: Any, case: MatchCase, fe: str) -> None:
    from matplotlib.patches import Circle

    prior_az, prior_el = _az_el(case.prior_t)
    det_az, det_el = _az_el(case.bearings)
    dist = np.linalg.norm(case.prior_t, axis=1)
    for k, j in enumerate(case.prior_ids):
        ax.plot(prior_az[k], prior_el[k], "o", mfc="none", mec=drone_colour(int(j)), ms=9)
        ax.annotate(
            str(j),
            (prior_az[k], prior_el[k]),
            fontsize=7,
            xytext=(4, 4),
            textcoords="offset points",
        )
    for d, lab in enumerate(case.labels):
        if lab < 0:
            ax.plot(det_az[d], det_el[d], "x", color="black", ms=7)
        else:
            ax.plot(det_az[d], det_el[d], "*", color=drone_colour(int(case.prior_ids[lab])), ms=9)
    for k, d in enumerate(case.assignment[fe]):
        if d < 0:
            continue
        ok = case.labels[d] == k
        ax.plot(
            [prior_az[k], det_az[d]],
            [prior_el[k], det_el[d]],
            "-",
            color="green" if ok else "red",
            lw=1.5,
        )
        radius = math.degrees(math.sqrt(float(case.variance[fe][k])) / max(float(dist[k]), 0.1))
        ax.add_patch(Circle((det_az[d], det_el[d]), min(radius, 30.0), color="magenta", alpha=0.2))
    ax.set_xlim(-100.0, 100.0)
    ax.set_ylim(-45.0, 45.0)
    ax.set_aspect("equal")
    ax.set_xlabel("azimuth [deg; observer body]")
    ax.set_ylabel("elevation [deg]")


def plot_cases(cases: Sequence[MatchCase], scene: str, path: Path) -> Path:
    """One row per case, one column per front end: priors (circles, numbered), detections
    (stars coloured by true drone, x = fake), matches (green right, red wrong) and the
    matched position's std as a magenta disc (angular size std / prior distance)."""
    from matplotlib.figure import Figure

    rows = max(1, len(cases))
    fig = Figure(figsize=(13.0, 2.9 * rows + 0.8), layout="constrained")
    axes = fig.subplots(rows, len(FRONT_ENDS), squeeze=False)
    for r, case in enumerate(cases):
        for c, fe in enumerate(FRONT_ENDS):
            _draw_case(axes[r][c], case, fe)
            axes[r][c].set_title(
                f"{case.title}\n{fe} | frame {case.frame}, drone {case.drone}", fontsize=8
            )
    if not cases:
        for ax in axes.ravel():
            ax.set_axis_off()
    fig.suptitle(f"Matching cases, {scene}: same priors and detections for every front end")
    return save_png(fig, path)
