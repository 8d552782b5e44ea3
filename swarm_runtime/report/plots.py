"""The run report's plots, drawn on ``matplotlib.figure.Figure`` objects, never through
pyplot, so no GUI backend and no global matplotlib state is touched (PNG output goes
through Agg)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from estimator.metrics import grouped_rmse
from swarm_runtime.report.metrics import LOAD
from swarm_runtime.report.tables import RunData, RunInfo


def save_png(fig: Any, path: Path) -> Path:
    """Write a matplotlib Figure as PNG atomically (a killed run leaves no half image)."""
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png", dpi=100)
    os.replace(tmp, path)
    return path


def drone_colour(i: int) -> Any:
    """The plot colour of drone (or agent) i, the same in every plot."""
    from matplotlib import colormaps

    return colormaps["tab20"](i % 20)


def _title(ax: Any, info: RunInfo, what: str) -> None:
    pgo = "on" if info.pgo else "off"
    ax.set_title(f"{what}\n{info.scenario} | matcher {info.matcher} | pgo {pgo}", fontsize=9)


def _frame_series(
    frame: np.ndarray, time_s: np.ndarray, errors: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per distinct frame: (F,) mean time [s] and (F,) RPE RMSE [m]."""
    ids, per = grouped_rmse(errors, frame.astype(np.int64))
    inv = np.searchsorted(ids, frame.astype(np.int64))
    t = np.bincount(inv, weights=time_s, minlength=ids.size) / np.bincount(inv, minlength=ids.size)
    return t, per


def _plot_trajectories(ax: Any, data: RunData) -> None:
    est = data.estimates
    observers = np.unique(est["observer"]).astype(np.int64)
    obs = 0 if 0 in observers else int(observers.min()) if observers.size else 0
    rows = est["observer"] == obs
    for j in np.unique(est["target"][rows]).astype(np.int64):
        sel = rows & (est["target"] == j)
        order = np.argsort(est["frame"][sel], kind="stable")
        c = drone_colour(int(j))
        ax.plot(
            est["true_x"][sel][order], est["true_y"][sel][order], "-", color=c, label=f"drone {j}"
        )
        ax.plot(est["est_x"][sel][order], est["est_y"][sel][order], "--", color=c, lw=0.8)
    ax.set_xlabel(f"x [m; drone {obs} body frame]")
    ax.set_ylabel(f"y [m; drone {obs} body frame]")
    ax.set_aspect("equal", adjustable="datalim")
    _title(
        ax, data.info, f"Relative positions seen from drone {obs} (solid true, dashed estimated)"
    )


def _plot_rpe(ax: Any, data: RunData, errors: np.ndarray) -> None:
    est = data.estimates
    for k, obs in enumerate(np.unique(est["observer"]).astype(np.int64)):
        sel = est["observer"] == obs
        t, per = _frame_series(est["frame"][sel], est["time_s"][sel], errors[sel])
        ax.plot(t, per, lw=0.7, color=drone_colour(k), label=f"observer {obs}")
    t, per = _frame_series(est["frame"], est["time_s"], errors)
    ax.plot(t, per, lw=2.0, color="black", label="swarm")
    ax.set_xlabel("simulated time [s]")
    ax.set_ylabel("RPE RMSE per frame [m]")
    _title(ax, data.info, "Relative position error over time")


def _plot_comm(ax: Any, data: RunData) -> None:
    comm = data.comm
    if comm is not None:
        swarm = np.isin(comm["topic"], LOAD)
        for a in np.unique(comm["agent"][swarm]).astype(np.int64):
            sel = swarm & (comm["agent"] == a)
            sec = comm["second"][sel].astype(np.int64)
            seconds = np.unique(sec)
            tx = np.bincount(np.searchsorted(seconds, sec), weights=comm["tx_bytes"][sel])
            ax.plot(seconds, tx, marker=".", color=drone_colour(int(a)), label=f"agent {a}")
    ax.set_xlabel("simulated time [s]")
    ax.set_ylabel("tx [B/s] (pvo + poses)")
    _title(ax, data.info, "Swarm transmit load per agent")


def _plot_pairs(fig: Any, ax: Any, data: RunData, errors: np.ndarray) -> None:
    est = data.estimates
    ids = np.concatenate([est["observer"], est["target"], [data.info.drones - 1]])
    n = max(int(ids.max()) + 1, 1)
    key = est["observer"].astype(np.int64) * n + est["target"].astype(np.int64)
    keys, per = grouped_rmse(errors, key)
    grid = np.full(n * n, np.nan)
    grid[keys] = per
    im = ax.imshow(grid.reshape(n, n), cmap="viridis", origin="upper")
    fig.colorbar(im, ax=ax, label="RPE RMSE [m]")
    ax.set_xlabel("target drone")
    ax.set_ylabel("observer drone")
    _title(ax, data.info, "RPE RMSE per observer-target pair")


MAIN_PLOTS = ("trajectories", "rpe", "comm")  # beside metrics.json; the rest in plots/


def write_plots(data: RunData, errors: np.ndarray, run_dir: Path) -> tuple[Path, ...]:
    """Draw the report PNGs: the three main ones into run_dir, the pair heat map into
    run_dir/plots. errors: (rows,) RPE of each estimate [m]."""
    from matplotlib.figure import Figure

    plot_dir = run_dir / "plots"
    plot_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in ("trajectories", "rpe", "comm", "rpe_pairs"):
        fig = Figure(figsize=(7.0, 5.5), layout="constrained")
        ax = fig.subplots()
        if name == "trajectories":
            _plot_trajectories(ax, data)
        elif name == "rpe":
            _plot_rpe(ax, data, errors)
        elif name == "comm":
            _plot_comm(ax, data)
        else:
            _plot_pairs(fig, ax, data, errors)
        if name != "rpe_pairs" and ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        target = run_dir if name in MAIN_PLOTS else plot_dir
        paths.append(save_png(fig, target / f"{name}.png"))
    return tuple(paths)
