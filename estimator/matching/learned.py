"""The learned matcher as the agents run it: a numpy forward pass of the trained network.

:class:`LearnedMatcher` loads weights exported from :class:`estimator.matching.gnn.MatcherNet`
(an ``.npz`` of the float32 weights, packed, plus the network config as JSON) and
computes, for one frame, exactly what the torch model computes (tested to 1e-5 on the
shipped weights), without importing torch: an agent then starts in a fraction of a
second and stays small in memory.

The Sinkhorn iterations run in the exp domain with each row scaled by its maximum, which
is the log-space algorithm of :mod:`estimator.matching.sinkhorn` up to rounding: every
valid row and column keeps at least one entry of 1 (its maximum, the dustbin row's
entries), so nothing underflows that carries mass.
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from estimator.matching.base import UNMATCHED_VARIANCE_M2, MatchInput, MatchResult, unmatched_result
from estimator.matching.features import POSITION_SCALE_M, frame_features

NEG = -1e4  # as estimator.matching.sinkhorn.NEG
MASK_LOGIT = -1e9
MIN_LOG_VAR = math.log(1e-4)
MAX_LOG_VAR = math.log(UNMATCHED_VARIANCE_M2)
LN_EPS = 1e-5
CONFIG_KEY = "__config__"
INDEX_KEY = "__index__"  # JSON [[name, shape], ...] of the packed weights, in order
PACKED_KEY = "__weights__"  # every weight as float32, raveled and concatenated
DEFAULT_WEIGHTS = "learned-v1.npz"


def default_weights_path() -> Path:
    """The weights shipped in the package (estimator/matching/weights/)."""
    return Path(str(resources.files("estimator.matching") / "weights" / DEFAULT_WEIGHTS))


def save_weights(path: Path, weights: dict[str, np.ndarray], config: dict[str, Any]) -> None:
    """Write weights (name -> array) and the network config into one ``.npz`` file.

    The weights go as one packed float32 array plus a JSON index of names and shapes, not
    compressed: float32 weights hardly compress (1.34 MB zipped of 1.42 MB), and one
    array loads in about 1 ms where 146 zipped ones took 27 ms of an agent's start-up.
    """
    arrays = {k: np.asarray(v, dtype=np.float32) for k, v in weights.items()}
    index = [[k, list(a.shape)] for k, a in arrays.items()]
    packed = np.concatenate([a.ravel() for a in arrays.values()] or [np.zeros(0, np.float32)])
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        parts = {CONFIG_KEY: _json_bytes(config), INDEX_KEY: _json_bytes(index), PACKED_KEY: packed}
        np.savez(f, **parts)  # type: ignore[arg-type]


def load_weights(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a file written by :func:`save_weights`: (float64 weights, config dict).

    Also reads the earlier layout (one compressed float32 array per weight).
    """
    try:
        with np.load(path) as z:
            if CONFIG_KEY not in z.files:
                raise ValueError(f"{path}: not a matcher weights file (no {CONFIG_KEY} entry)")
            config = json.loads(bytes(z[CONFIG_KEY]).decode())
            if PACKED_KEY in z.files:
                weights = _unpack(z[PACKED_KEY], json.loads(bytes(z[INDEX_KEY]).decode()), path)
            else:
                weights = {k: z[k].astype(np.float64) for k in z.files if k != CONFIG_KEY}
    except (OSError, EOFError, KeyError, ValueError) as exc:
        if isinstance(exc, ValueError) and str(exc).startswith(f"{path}: "):
            raise
        raise ValueError(f"{path}: cannot read matcher weights ({exc})") from None
    return weights, config


def _json_bytes(obj: Any) -> np.ndarray:
    return np.frombuffer(json.dumps(obj).encode(), dtype=np.uint8)


def _unpack(packed: np.ndarray, index: list[Any], path: Path) -> dict[str, np.ndarray]:
    """Split the packed float32 array (K,) into float64 weights by the index
    [[name, shape], ...]; ValueError if the sizes disagree."""
    sizes = [math.prod(shape) for _, shape in index]
    if packed.ndim != 1 or sum(sizes) != packed.size:
        raise ValueError(
            f"{path}: the weight index describes {sum(sizes)} values, the file holds "
            f"{packed.size}; the file is damaged: export the weights again"
        )
    flat = packed.astype(np.float64)
    bounds = np.cumsum([0, *sizes])
    return {
        str(name): flat[a:b].reshape(shape)
        for (name, shape), a, b in zip(index, bounds[:-1], bounds[1:], strict=True)
    }


def _layer_norm(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """torch.nn.LayerNorm over the last axis of x (N, F); w, b: (F,)."""
    xc = x - np.add.reduce(x, axis=-1, keepdims=True) / x.shape[-1]
    inv = 1.0 / np.sqrt(np.einsum("nf,nf->n", xc, xc) / x.shape[-1] + LN_EPS)
    xc *= inv[:, None]
    xc *= w
    xc += b
    return xc


class NumpyNet:
    """The forward pass of MatcherNet for one frame, from exported weights."""

    def __init__(self, weights: dict[str, np.ndarray], config: dict[str, Any]) -> None:
        self.w = weights
        self.feature_dim = int(config["feature_dim"])
        self.heads = int(config["heads"])
        self.n_blocks = 2 * int(config["layers"])
        self.iters = int(config["sinkhorn_iters"])
        self.threshold = float(config["match_threshold"])
        self._mlps: dict[str, list[tuple[str, ...]]] = {}
        # pre-transposed fused projections: x @ qkv[k] = [q / sqrt(dh), k, v]
        f, dh = self.feature_dim, self.feature_dim // self.heads
        s = np.repeat([1.0 / math.sqrt(dh), 1.0, 1.0], f)
        self._qkv, self._qkv_b, self._out, self._out_b = [], [], [], []
        for k in range(self.n_blocks):
            pre = f"blocks.{k}.att."
            W = np.concatenate([weights[pre + n + ".weight"] for n in "qkv"], axis=0)
            bias = np.concatenate([weights[pre + n + ".bias"] for n in "qkv"])
            self._qkv.append(np.ascontiguousarray(W.T * s))
            self._qkv_b.append(bias * s)
            self._out.append(np.ascontiguousarray(weights[pre + "out.weight"].T))
            self._out_b.append(weights[pre + "out.bias"])
        self._wt = {k: np.ascontiguousarray(v.T) for k, v in weights.items() if v.ndim == 2}

    def _mlp(self, prefix: str, x: np.ndarray) -> np.ndarray:
        """Run the nn.Sequential at ``prefix`` (Linear / LayerNorm / ReLU, by state names)."""
        steps = self._mlps.get(prefix)
        if steps is None:
            steps = self._mlps[prefix] = self._parse(prefix)
        w = self.w
        for step in steps:
            if step[0] == "linear":
                x = x @ self._wt[step[1]] + w[step[2]]
            elif step[0] == "norm":
                x = _layer_norm(x, w[step[1]], w[step[2]])
            else:
                x = np.maximum(x, 0.0)
        return x

    def _parse(self, prefix: str) -> list[tuple[str, ...]]:
        """Layer sequence of an MLP built by gnn._mlp: linear, [norm], relu, ..., linear."""
        idx = sorted({int(k[len(prefix) :].split(".")[0]) for k in self.w if k.startswith(prefix)})
        steps: list[tuple[str, ...]] = []
        for i in idx:
            wk, bk = f"{prefix}{i}.weight", f"{prefix}{i}.bias"
            if self.w[wk].ndim == 2:
                if steps:
                    steps.append(("relu",))
                steps.append(("linear", wk, bk))
            else:
                steps.append(("norm", wk, bk))
        return steps

    def _attention(self, k: int, x: np.ndarray, bias: np.ndarray, keep: np.ndarray) -> np.ndarray:
        """One attention block; bias: (N, N) 0 where allowed, MASK_LOGIT elsewhere;
        keep: (N, 1) 1 for nodes with at least one allowed key, else 0."""
        h = self.heads
        n, f = x.shape
        qkv = (x @ self._qkv[k] + self._qkv_b[k]).reshape(n, 3, h, f // h).transpose(1, 2, 0, 3)
        logits = qkv[0] @ qkv[1].transpose(0, 2, 1) + bias
        logits -= np.maximum.reduce(logits, axis=-1, keepdims=True)
        att = np.exp(logits)
        att *= keep / np.add.reduce(att, axis=-1, keepdims=True)
        out = (att @ qkv[2]).transpose(1, 0, 2).reshape(n, f)
        y: np.ndarray = out @ self._out[k] + self._out_b[k]
        return y

    def scores(
        self, prior_nodes: np.ndarray, det_nodes: np.ndarray, ang_var: np.ndarray
    ) -> np.ndarray:
        """(P, D) pre-Sinkhorn scores of one frame."""
        w = self.w
        p = prior_nodes.shape[0]
        x = np.concatenate([prior_nodes, det_nodes], axis=0)
        n = x.shape[0]
        is_prior = np.arange(n) < p
        same = is_prior[:, None] == is_prior[None, :]
        masks = [
            (np.where(m, 0.0, MASK_LOGIT), np.any(m, axis=-1)[:, None].astype(float))
            for m in (same, ~same)
        ]
        f = self._mlp("encoder.", x)
        for k in range(self.n_blocks):
            msg = self._attention(k, f, *masks[k % 2])
            f = f + self._mlp(f"blocks.{k}.mlp.", np.concatenate([f, msg], axis=1))
        g = f @ w["final.weight"].T + w["final.bias"]
        dot = g[:p] @ g[p:].T / math.sqrt(self.feature_dim)
        cos = prior_nodes[:, :3] @ det_nodes[:, :3].T
        s2 = ang_var + math.exp(2.0 * float(w["log_s0"]))
        geo = math.exp(float(w["log_c1"])) * (cos - 1.0) / s2[:, None]
        out: np.ndarray = dot + geo - float(w["c2"]) * np.log(s2)[:, None]
        return out

    def assignment(self, s: np.ndarray) -> np.ndarray:
        """(P+1, D+1) match probabilities (valid rows sum to 1), dustbins last."""
        p, d = s.shape
        alpha = float(self.w["bin_score"])
        log_k = np.full((p + 1, d + 1), alpha)
        log_k[:p, :d] = s
        mu = np.ones(p + 1)
        nu = np.ones(d + 1)
        mu[p], nu[d] = d, p
        total = p + d
        mu, nu = mu / total, nu / total
        if d == 0:
            mu[p] = 0.0
        if p == 0:
            nu[d] = 0.0
        K = np.exp(log_k - log_k.max(axis=1, keepdims=True))
        # no padding here, so every row and column of K holds an entry of 1 (its row maximum
        # or the dustbin row): K @ b and K^T a stay positive, no guard needed
        b = np.ones(d + 1)
        a = mu
        Kt = np.ascontiguousarray(K.T)
        for _ in range(self.iters):
            a = mu / (K @ b)
            b = nu / (Kt @ a)
        out: np.ndarray = a[:, None] * K * b[None, :] * total
        return out

    def head_outputs(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P, HEAD_DIM) head features -> (P, 3) position correction [m], (P,) log variance."""
        return self._mlp("pos_head.", h), self._mlp("cov_head.", h)[:, 0]


class LearnedMatcher:
    """Matcher protocol around :class:`NumpyNet` (one frame at a time, no torch)."""

    name = "learned"

    def __init__(self, weights_path: Path | None = None) -> None:
        self.weights_path = weights_path or default_weights_path()
        weights, config = load_weights(self.weights_path)
        self.net = NumpyNet(weights, config)

    def match(self, inp: MatchInput) -> MatchResult:
        p, d = inp.n_priors, inp.n_detections
        if p == 0 or d == 0:  # nothing to match: the network would send every row to the bin
            return unmatched_result(inp)
        ft = frame_features(inp.prior_t, inp.prior_var, inp.ranges_m, inp.bearings)
        net = self.net
        s = net.scores(ft.prior_nodes, ft.det_nodes, ft.ang_var)
        P = net.assignment(s)
        core = P[:p, :d]
        best = core.argmax(axis=1)
        prob = core[np.arange(p), best]
        mutual = core.argmax(axis=0)[best] == np.arange(p)
        ok = mutual & (prob > net.threshold)
        soft_logits = s - s.max(axis=1, keepdims=True)
        soft = np.exp(soft_logits)
        soft /= soft.sum(axis=1, keepdims=True)
        mean = soft @ ft.bearings
        mean /= np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-9)
        spread = (soft * np.linalg.norm(ft.bearings[None] - mean[:, None], axis=2)).sum(1)
        raw = ft.distance[:, None] * ft.bearings[best]
        h = np.concatenate(
            [
                raw / POSITION_SCALE_M,
                ft.prior_t / POSITION_SCALE_M,
                spread[:, None],
                prob[:, None],
                ft.has_range[:, None].astype(float),
                ft.log_std[:, None] / 3.0,
            ],
            axis=1,
        )
        corr, log_var = net.head_outputs(h)
        var = np.exp(np.clip(log_var, MIN_LOG_VAR, MAX_LOG_VAR))
        return MatchResult(
            assignment=np.where(ok, best, -1).astype(np.int64),
            position=np.where(ok[:, None], raw + corr, ft.prior_t),
            variance=np.where(ok, var, UNMATCHED_VARIANCE_M2),
            score=np.where(ok, prob, 0.0),
        )
