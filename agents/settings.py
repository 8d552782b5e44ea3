"""From the scenario to one agent's estimator: its settings, its matcher, its first state.

The scenario is read here once, at the agent's edge; the estimator below gets typed
settings (:class:`estimator.local.EstimatorConfig`) and arrays.
"""

from __future__ import annotations

import numpy as np

from estimator.geometry import so3_exp
from estimator.local import MAX_VAR_M2, MAX_VAR_RAD2, EstimatorConfig
from estimator.matching import Matcher, build_matcher
from estimator.pgo import PgoConfig
from estimator.propagation import ProcessNoise
from swarm_runtime.scenario import Scenario
from swarm_runtime.scenario.formation import takeoff_poses
from swarm_runtime.scenario.settings import InitMode

INIT_ROT_SIGMA_RAD = float(np.deg2rad(1.0))  # [rad] take-off plan heading uncertainty
SIMPLE_MATCH_VAR_SCALE = 0.03  # see PgoSettings.observation_var_scale


def estimator_config(scenario: Scenario, drone: int, pgo: bool | None = None) -> EstimatorConfig:
    """The estimator settings of ``drone`` from the scenario (``pgo`` overrides it)."""
    s = scenario
    return EstimatorConfig(
        n_drones=s.n_drones,
        self_id=drone,
        noise=ProcessNoise(
            trans_sigma_m=s.sensors.pvo.trans_noise_m,
            rot_sigma_rad=float(np.deg2rad(s.sensors.pvo.rot_noise_deg)),
        ),
        uwb_sigma_m=s.sensors.uwb.noise_m if s.pgo.range_sigma_m is None else s.pgo.range_sigma_m,
        use_observations=s.matcher.kind != "none",
        pgo_enabled=s.pgo.enabled if pgo is None else pgo,
        use_ranges=s.pgo.use_ranges,
        use_shares=s.pgo.use_shares,
        use_pair_ranges=s.pgo.use_pair_ranges,
        prior_inflation=s.pgo.prior_inflation,
        observation_var_scale=observation_var_scale(s),
        ego=s.pgo.ego,
        joint_prior=s.pgo.joint_prior,
        share_inflation=s.pgo.share_inflation,
        pgo=PgoConfig(
            huber_delta=s.pgo.huber_delta,
            huber_curvature=s.pgo.huber_curvature,
            max_nfev=max_nfev(s),
            tol=s.pgo.tolerance,
            solver=s.pgo.solver,
            warm_steps=s.pgo.warm_steps,
        ),
    )


def max_nfev(scenario: Scenario) -> int:
    """The PGO's cap on scipy evaluations: ``pgo.max_nfev``, and in realtime mode at most
    ``pgo.realtime_max_nfev``."""
    p = scenario.pgo
    if scenario.mode == "realtime" and p.realtime_max_nfev is not None:
        return min(p.max_nfev, p.realtime_max_nfev)
    return p.max_nfev


def observation_var_scale(scenario: Scenario) -> float:
    """The PGO's factor on matcher variances: the scenario's, else the matcher default."""
    if scenario.pgo.observation_var_scale is not None:
        return scenario.pgo.observation_var_scale
    return SIMPLE_MATCH_VAR_SCALE if scenario.matcher.kind == "simple" else 1.0


def initial_state(scenario: Scenario, drone: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first relative poses and their variances: (N,4,4) T_i_j, (N,) var_t, var_r.

    ``estimator.init`` plan: the take-off plan with seeded noise (init_noise_m, 1 degree);
    coarse: the plan with seeded errors of coarse_position_m per axis and coarse_yaw_deg
    of yaw, and honest variances; unknown: no prior (identity at the variance caps).
    """
    e, n = scenario.estimator, scenario.n_drones
    if e.init is InitMode.UNKNOWN:
        return np.tile(np.eye(4), (n, 1, 1)), np.full(n, MAX_VAR_M2), np.full(n, MAX_VAR_RAD2)
    T_W = takeoff_poses(scenario)
    T_W_i_inv = np.linalg.inv(T_W[drone])
    rng = np.random.default_rng([scenario.seed, 7919, drone])
    T = T_W_i_inv[None] @ T_W
    coarse = e.init is InitMode.COARSE
    sigma = e.coarse_position_m if coarse else e.init_noise_m
    T[:, :3, 3] += rng.normal(0.0, sigma, (n, 3))
    if coarse:
        rot = np.zeros((n, 3))
        rot[:, 2] = rng.normal(0.0, np.deg2rad(e.coarse_yaw_deg), n)
        var_r = np.full(n, min(float(np.deg2rad(e.coarse_yaw_deg)) ** 2, MAX_VAR_RAD2))
    else:
        rot = rng.normal(0.0, INIT_ROT_SIGMA_RAD, (n, 3))
        var_r = np.full(n, INIT_ROT_SIGMA_RAD**2)
    T[:, :3, :3] = T[:, :3, :3] @ so3_exp(rot)
    T[drone] = np.eye(4)
    var_t = np.full(n, max(sigma**2, 1e-4))
    return T, var_t, var_r


def make_matcher(scenario: Scenario) -> Matcher:
    """The scenario's matcher (the learned one with the scenario's weights, if set)."""
    return build_matcher(scenario.matcher, scenario.estimator.learned_weights)
