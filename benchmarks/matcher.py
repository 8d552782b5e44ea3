"""The learned matcher: forward time on one thread, and calibration of its covariances.

    .venv/bin/python benchmarks/matcher.py speed                 # 15 priors, 20 slots
    .venv/bin/python benchmarks/matcher.py calibration scenarios/forest-8.yaml ...
    .venv/bin/python benchmarks/matcher.py --quick               # both, small (CI)

``speed`` times one frame of 15 priors and 20 detection slots (12 real, 8 fakes): the
agents' numpy forward pass, the torch model (eager, float32) and Simple Match, each on one
thread; prints median and p99 in milliseconds.

``calibration`` runs each scenario in lockstep in one process (the agents' code, every
message delivered) with the learned matcher in every agent, and scores the front end's
matched pairs against the ground truth: mean of e^T S^-1 e / 3 (S = variance x I, e the
position error) over all matched pairs and over the correct ones, and the Spearman rank
correlation between the predicted variance and |e|, and the mean |e| of the pairs in the
lowest and in the highest quarter of predicted variance.
"""

from __future__ import annotations

from swarm_runtime.process import one_blas_thread

one_blas_thread()  # before numpy is imported (swarm_runtime.process)

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from estimator.matching.base import MatchInput  # noqa: E402
from estimator.matching.learned import LearnedMatcher  # noqa: E402
from estimator.matching.simple import SimpleMatcher  # noqa: E402
from estimator.metrics import spearman  # noqa: E402


def frame(rng: np.random.Generator, p: int = 15, d: int = 20, seen: int = 12) -> MatchInput:
    """A synthetic frame: p neighbours at 3-10 m, ``seen`` detected, the rest fakes."""
    prior = rng.normal(size=(p, 3))
    prior = prior / np.linalg.norm(prior, axis=1, keepdims=True) * rng.uniform(3, 10, (p, 1))
    true = prior + rng.normal(size=(p, 3)) * 0.1
    b = np.concatenate([true[:seen], rng.normal(size=(d - seen, 3))])
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    return MatchInput(prior, np.arange(p), np.linalg.norm(true, axis=1), b, np.full(p, 0.04))


def _time(fn: Callable[[], object], repeats: int) -> np.ndarray:
    for _ in range(min(20, repeats)):
        fn()
    out = np.empty(repeats)
    for k in range(repeats):
        t0 = time.perf_counter()
        fn()
        out[k] = time.perf_counter() - t0
    return out * 1e3


def speed(repeats: int) -> None:
    inp = frame(np.random.default_rng(0))
    learned = LearnedMatcher()
    simple = SimpleMatcher(0.99)
    rows = [("learned-numpy", _time(lambda: learned.match(inp), repeats))]
    try:
        import torch

        from estimator.matching.config import GnnConfig
        from estimator.matching.features import frame_features
        from estimator.matching.gnn import MatcherNet, collate, import_weights
        from estimator.matching.learned import load_weights

        torch.set_num_threads(1)
        weights, config = load_weights(learned.weights_path)
        net = MatcherNet(GnnConfig.from_dict(config))
        import_weights(net, weights)
        net.eval()

        def torch_forward() -> None:
            ft = frame_features(inp.prior_t, inp.prior_var, inp.ranges_m, inp.bearings)
            with torch.no_grad():
                net(collate([ft]))

        rows.append(("learned-torch", _time(torch_forward, repeats)))
    except ImportError:
        print("(torch not installed: torch forward not timed)")
    rows.append(("simple@0.99", _time(lambda: simple.match(inp), repeats)))
    print(f"one frame, {inp.n_priors} priors, {inp.n_detections} detection slots, one thread")
    print(f"{'matcher':<16}{'median_ms':>10}{'p99_ms':>10}")
    for name, t in rows:
        print(f"{name:<16}{np.median(t):>10.3f}{np.percentile(t, 99):>10.3f}")


def calibration(paths: list[str], overrides: list[str]) -> None:
    from swarm_runtime.scenario import load_scenario
    from swarm_runtime.training.data import lockstep_front_ends

    print(
        f"{'scenario':<12}{'matched':>8}{'correct':>8}{'nees_all':>10}{'nees_ok':>9}"
        f"{'nees_med':>9}{'spearman':>9}{'rmse_ok_m':>10}{'err_q1_m':>9}{'err_q4_m':>9}"
    )
    for path in paths:
        sc = load_scenario(path, [*overrides, "matcher=learned"])
        err, var, ok = [], [], []
        for rec in lockstep_front_ends(sc, LearnedMatcher):
            m = rec.result.matched
            a = rec.result.assignment[m]
            err.append(np.linalg.norm(rec.result.position[m] - rec.truth[m], axis=1))
            var.append(rec.result.variance[m])
            lab = rec.labels
            ok.append(np.array([lab[j] == k for j, k in zip(a, np.flatnonzero(m), strict=True)]))
        e, v = np.concatenate(err), np.concatenate(var)
        c = np.concatenate(ok).astype(bool)
        nees = e**2 / v / 3.0
        q1, q3 = np.quantile(v, [0.25, 0.75])
        print(
            f"{sc.name:<12}{e.size:>8}{int(c.sum()):>8}{nees.mean():>10.3f}"
            f"{nees[c].mean():>9.3f}{np.median(nees):>9.3f}{spearman(v, e):>9.3f}"
            f"{np.sqrt(np.mean(e[c] ** 2)):>10.4f}"
            f"{np.mean(e[v <= q1]):>9.4f}{np.mean(e[v >= q3]):>9.4f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("what", nargs="?", choices=["speed", "calibration"], default="speed")
    ap.add_argument("scenarios", nargs="*", help="scenario files (calibration)")
    ap.add_argument("--set", action="append", default=[], help="scenario override KEY=VALUE")
    ap.add_argument("--repeats", type=int, default=500)
    ap.add_argument("--quick", action="store_true", help="both benchmarks, small (CI)")
    args = ap.parse_args()
    if args.quick:
        speed(50)
        calibration(["scenarios/los-5.yaml"], ["duration_s=2"])
    elif args.what == "speed":
        speed(args.repeats)
    else:
        if not args.scenarios:
            ap.error("calibration needs at least one scenario file")
        calibration(args.scenarios, args.set)


if __name__ == "__main__":
    main()
