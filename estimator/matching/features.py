"""Input features of the learned matcher, shared by training (torch) and inference (numpy).

One frame of observer i becomes two node sets, P prior nodes (ids known) and D detection
nodes (anonymous), each with :data:`NODE_DIM` features:

    [b_x, b_y, b_z, is_prior, log_ang, range_dev, has_range]

b is the unit bearing [-; observer body frame]. For priors, ``log_ang`` is the log of the
prior's angular uncertainty sigma_t / ||t|| [log rad] (centred on log 0.05), ``range_dev``
is tanh((range - ||t||) / (2 sigma_t + 0.1 m)) (how far the UWB range disagrees with the
prior's distance) and ``has_range`` flags a finite range; detections have zeros there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.geometry import unit

NODE_DIM = 7  # features per node
HEAD_DIM = 10  # features of the position and covariance heads
DEFAULT_PRIOR_STD_M = 0.3  # [m] used when the caller gives no prior variance
MIN_DISTANCE_M = 0.5  # [m] floor of ||t|| in the angular uncertainty
LOG_ANG_CENTRE = np.log(0.05)  # [log rad]
POSITION_SCALE_M = 10.0  # [m] positions enter the heads divided by this


@dataclass(frozen=True)
class FrameFeatures:
    """Numerical inputs of one frame.

    prior_nodes: (P, NODE_DIM); det_nodes: (D, NODE_DIM).
    ang_var: (P,) prior angular variance (sigma_t / ||t||)^2 [rad^2].
    prior_t: (P, 3) [m]; distance: (P,) the distance used for a match: the UWB range where
    finite, else ||prior_t|| [m]; has_range: (P,) bool; log_std: (P,) log prior std [log m].
    bearings: (D, 3) unit detection bearings.
    """

    prior_nodes: np.ndarray
    det_nodes: np.ndarray
    ang_var: np.ndarray
    prior_t: np.ndarray
    distance: np.ndarray
    has_range: np.ndarray
    log_std: np.ndarray
    bearings: np.ndarray


def frame_features(
    prior_t: np.ndarray,
    prior_var: np.ndarray | None,
    ranges_m: np.ndarray,
    bearings: np.ndarray,
) -> FrameFeatures:
    """Build the node features of one frame.

    prior_t: (P, 3) prior neighbour positions [m; observer body frame].
    prior_var: (P,) isotropic prior position variance [m^2], or None (then
        DEFAULT_PRIOR_STD_M^2).
    ranges_m: (P,) UWB ranges [m], nan where none. bearings: (D, 3) detections.
    """
    prior_t = np.asarray(prior_t, dtype=float).reshape(-1, 3)
    p = prior_t.shape[0]
    var = (
        np.full(p, DEFAULT_PRIOR_STD_M**2)
        if prior_var is None
        else np.asarray(prior_var, dtype=float).reshape(p)
    )
    std = np.sqrt(np.clip(var, 1e-6, 1e4))
    ranges = np.asarray(ranges_m, dtype=float).reshape(p)
    has_range = np.isfinite(ranges) & (ranges > 0)
    norm = np.linalg.norm(prior_t, axis=1)
    dist = np.maximum(norm, MIN_DISTANCE_M)
    ang = np.minimum(std / dist, 3.0)
    log_ang = np.log(ang) - LOG_ANG_CENTRE
    r = np.where(has_range, ranges, norm)
    range_dev = np.where(has_range, np.tanh((r - norm) / (2.0 * std + 0.1)), 0.0)
    b_p = unit(prior_t)
    prior_nodes = np.concatenate(
        [b_p, np.ones((p, 1)), log_ang[:, None], range_dev[:, None], has_range[:, None]], axis=1
    )
    b_d = unit(np.asarray(bearings, dtype=float).reshape(-1, 3))
    det_nodes = np.concatenate([b_d, np.zeros((b_d.shape[0], 4))], axis=1)
    return FrameFeatures(
        prior_nodes=prior_nodes,
        det_nodes=det_nodes,
        ang_var=ang**2,
        prior_t=prior_t,
        distance=np.where(has_range, r, dist),
        has_range=has_range,
        log_std=np.log(std),
        bearings=b_d,
    )
