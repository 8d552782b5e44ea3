"""Drawing :class:`~swarm_runtime.view.scene.SceneFrame` s into a Rerun recording stream.

Entities (all positions [m; world frame W]):

- ``world/trees``: the scenario's obstacles as cylinders (static);
- ``world/drones``: the true drones, orange, labelled with their id; ``world/drones/heading``
  the camera axis of each;
- ``world/observer_<i>/estimates``: observer i's estimate of every neighbour with its
  1-sigma sphere (radius sqrt(var), isotropic as the agents report it; drawn up to
  :data:`MAX_SIGMA_DRAWN_M`), in observer i's colour;
- ``world/observer_<i>/rays``: its detections as rays, green when matched to the right
  drone, red when matched wrongly, grey when unmatched;
- ``world/observer_<i>/ranges``: its UWB ranges, towards each ranged drone;
- ``plots/rpe/drone_<i>`` and ``plots/tx_bytes_s/drone_<i>``: time series of each agent's
  RPE [m] and inter-agent bytes sent [B/s].

Timelines: ``frame`` (sequence) and ``sim_time`` (simulated time [s]).
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from swarm_runtime.view.scene import Match, ObserverView, SceneFrame
from swarm_runtime.view.style import (
    DRONE_RADIUS_M,
    HEADING_M,
    MATCH_RGB,
    MAX_SIGMA_DRAWN_M,
    RANGE_RGBA,
    TREE_RGB,
    TRUTH_RGB,
    observer_rgb,
)

EYE_DIRECTION = (-0.55, -0.7, 0.45)  # the 3D view's eye, seen from the formation's centre
EYE_MARGIN_M = 6.0  # [m] eye distance beyond twice the formation's radius


def blueprint(positions_w: np.ndarray) -> rrb.Blueprint:
    """The layout: the 3D scene, following the formation (drones at positions_w (N, 3)
    [m; W]), beside the RPE and B/s plots."""
    centre = positions_w.mean(axis=0)
    radius = float(np.max(np.linalg.norm(positions_w - centre, axis=1), initial=1.0))
    eye_w = centre + np.array(EYE_DIRECTION) * (2.0 * radius + EYE_MARGIN_M)
    eye = rrb.EyeControls3D(
        position=tuple(float(c) for c in eye_w),
        look_target=tuple(float(c) for c in centre),
        eye_up=(0.0, 0.0, 1.0),
        tracking_entity="world/drones",
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="swarm", origin="world", eye_controls=eye),
            rrb.Vertical(
                rrb.TimeSeriesView(name="RPE per agent [m]", origin="plots/rpe"),
                rrb.TimeSeriesView(name="sent per agent [B/s]", origin="plots/tx_bytes_s"),
            ),
            column_shares=[3, 1],
        ),
        rrb.BlueprintPanel(state="hidden"),
        rrb.SelectionPanel(state="hidden"),
        rrb.TimePanel(state="collapsed"),
    )


class RerunSink:
    """Logs the world once, then frames, into ``rec``."""

    def __init__(self, rec: rr.RecordingStream) -> None:
        self.rec = rec
        self._series: set[int] = set()
        self._laid_out = False

    def world(self, obstacles: np.ndarray) -> None:
        """obstacles: (K, 4) [x_m, y_m, radius_m, height_m] [m; W] vertical cylinders."""
        if obstacles.shape[0] == 0:
            return
        centres = np.column_stack([obstacles[:, :2], obstacles[:, 3] / 2.0])
        self.rec.log(
            "world/trees",
            rr.Cylinders3D(
                lengths=obstacles[:, 3],
                radii=obstacles[:, 2],
                centers=centres,
                colors=[TREE_RGB],
                fill_mode="solid",
            ),
            static=True,
        )

    def frame(self, scene: SceneFrame) -> None:
        """Everything of one frame, at its time."""
        if not self._laid_out:
            self.rec.send_blueprint(blueprint(scene.positions_w))
            self._laid_out = True
        self.rec.set_time("frame", sequence=scene.frame)
        self.rec.set_time("sim_time", duration=scene.time_s)
        n = scene.positions_w.shape[0]
        self.rec.log(
            "world/drones",
            rr.Points3D(
                scene.positions_w,
                radii=DRONE_RADIUS_M,
                colors=[TRUTH_RGB],
                labels=[str(i) for i in range(n)],
            ),
        )
        self.rec.log(
            "world/drones/heading",
            rr.Arrows3D(
                origins=scene.positions_w, vectors=scene.forward_w * HEADING_M, colors=[TRUTH_RGB]
            ),
        )
        for view in scene.observers:
            self._observer(view)

    def _observer(self, v: ObserverView) -> None:
        base = f"world/observer_{v.drone}"
        rgb = observer_rgb(v.drone)
        if v.targets.size:
            self.rec.log(
                f"{base}/estimates",
                rr.Ellipsoids3D(
                    centers=v.estimates_w,
                    radii=np.minimum(v.sigma_m, MAX_SIGMA_DRAWN_M),
                    colors=[(*rgb, 140)],
                    fill_mode="solid",
                    labels=[f"{v.drone}:{j}" for j in v.targets],
                    show_labels=False,
                ),
            )
        colours = [MATCH_RGB[Match(int(m))] for m in v.ray_match]
        self.rec.log(f"{base}/rays", rr.LineStrips3D(v.rays_w, colors=colours, radii=0.02))
        self.rec.log(f"{base}/ranges", rr.LineStrips3D(v.ranges_w, colors=[RANGE_RGBA], radii=0.01))
        self._plots(v, rgb)

    def _plots(self, v: ObserverView, rgb: tuple[int, int, int]) -> None:
        if v.drone not in self._series:
            for name in ("rpe", "tx_bytes_s"):
                self.rec.log(
                    f"plots/{name}/drone_{v.drone}",
                    rr.SeriesLines(colors=[rgb], names=[f"drone {v.drone}"]),
                    static=True,
                )
            self._series.add(v.drone)
        if np.isfinite(v.rpe_m):
            self.rec.log(f"plots/rpe/drone_{v.drone}", rr.Scalars(v.rpe_m))
        if np.isfinite(v.tx_bytes_s):
            self.rec.log(f"plots/tx_bytes_s/drone_{v.drone}", rr.Scalars(v.tx_bytes_s))
