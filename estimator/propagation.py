"""Odometry propagation of relative poses and of neighbours' shared estimates.

Frames: observer i's body frame at time t. ``dT`` is a body-frame increment, the pose of a
drone's body at t in its own body frame at t-1 (4 x 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.geometry import propagate_relative


@dataclass(frozen=True)
class ProcessNoise:
    """Odometry noise per frame and per axis of *one* drone.

    trans_sigma_m: translation std per axis [m]. rot_sigma_rad: rotation std per axis [rad].
    stale_factor: variance multiplier applied when a neighbour's increment was lost and the
    last one is held instead [-].
    """

    trans_sigma_m: float = 0.1
    rot_sigma_rad: float = float(np.deg2rad(1.0))
    stale_factor: float = 4.0

    def relative_var_t(self, t_i_j: np.ndarray, stale: np.ndarray) -> np.ndarray:
        """Variance added to a relative position by one propagation step.

        t_i_j: (P, 3) relative positions [m; observer frame]. stale: (P,) bool.
        Returns (P,) isotropic variance [m^2]: both drones' translation noise plus the
        observer's rotation noise acting on the lever arm.
        """
        r2 = np.sum(np.asarray(t_i_j) ** 2, axis=-1)
        base = 2.0 * self.trans_sigma_m**2 + self.rot_sigma_rad**2 * r2
        return np.where(stale, self.stale_factor * base, base)

    def relative_var_r(self, stale: np.ndarray) -> np.ndarray:
        """(P,) rotation variance added per step [rad^2] (both drones' rotation noise)."""
        base = np.full(np.shape(stale), 2.0 * self.rot_sigma_rad**2)
        return np.where(stale, self.stale_factor * base, base)


def propagate_priors(T_i_j: np.ndarray, dT_i: np.ndarray, dT_j: np.ndarray) -> np.ndarray:
    """T_i_j(t) = inv(dT_i) T_i_j(t-1) dT_j.

    T_i_j: (P, 4, 4) neighbours in observer frame at t-1. dT_i: (4, 4). dT_j: (P, 4, 4).
    Returns (P, 4, 4) neighbours in observer frame at t.
    """
    return propagate_relative(T_i_j, dT_i, dT_j)
