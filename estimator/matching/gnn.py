"""The learned matcher's network in torch (training; the agents run the numpy port).

Architecture (the paper's graph match front end, see docs/learned-matcher.md):

1. A shared MLP encoder maps every node's features (:mod:`estimator.matching.features`)
   to ``feature_dim`` values.
2. ``layers`` times: multi-head attention along self edges (within the prior set, within
   the detection set), then along cross edges (between the sets), each followed by an MLP
   on [f || message] with a residual connection.
3. Scores S_ij = <g_i, g_j> / sqrt(F) + c1 (cos_ij - 1) / (s_i^2 + s0^2)
   - c2 log(s_i^2 + s0^2), where g is a final linear projection, cos_ij the cosine between
   prior bearing i and detection bearing j and s_i the prior's angular uncertainty. The
   last two terms are a Gaussian bearing likelihood (c1, c2, s0 learnable): they give
   the dot product a geometric starting point that the GNN refines.
4. Dustbin row/column with one learnable score; log-space Sinkhorn (``sinkhorn_iters``).
5. Mutual best matches with probability > ``match_threshold`` are valid.
6. Heads on h = [raw / 10, prior / 10, bearing spread, probability, has_range,
   log_std / 3], raw = distance x matched bearing: the position is raw + MLP_pos(h) [m],
   the isotropic variance exp(MLP_cov(h)) clamped to [1e-4, 10] m^2. Unmatched priors
   keep the prior position with variance 10 m^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from estimator.matching.base import UNMATCHED_VARIANCE_M2
from estimator.matching.config import GnnConfig
from estimator.matching.features import HEAD_DIM, NODE_DIM, POSITION_SCALE_M, FrameFeatures
from estimator.matching.sinkhorn import log_assignment, mutual_matches

MIN_LOG_VAR = math.log(1e-4)
MAX_LOG_VAR = math.log(UNMATCHED_VARIANCE_M2)
MASK_LOGIT = -1e9


@dataclass
class Batch:
    """Padded frames. P, D: the largest prior / detection counts in the batch.

    prior_nodes (B, P, NODE_DIM), det_nodes (B, D, NODE_DIM), prior_valid (B, P) bool,
    det_valid (B, D) bool, ang_var (B, P) [rad^2], prior_t (B, P, 3) [m], distance (B, P)
    [m], has_range (B, P) bool, log_std (B, P), bearings (B, D, 3).
    """

    prior_nodes: torch.Tensor
    det_nodes: torch.Tensor
    prior_valid: torch.Tensor
    det_valid: torch.Tensor
    ang_var: torch.Tensor
    prior_t: torch.Tensor
    distance: torch.Tensor
    has_range: torch.Tensor
    log_std: torch.Tensor
    bearings: torch.Tensor


def collate(frames: list[FrameFeatures], dtype: torch.dtype = torch.float32) -> Batch:
    """Pad a list of frames into a :class:`Batch`."""
    b = len(frames)
    p = max((f.prior_nodes.shape[0] for f in frames), default=0)
    d = max((f.det_nodes.shape[0] for f in frames), default=0)
    pn, dn = np.zeros((b, p, NODE_DIM)), np.zeros((b, d, NODE_DIM))
    pv, dv = np.zeros((b, p), bool), np.zeros((b, d), bool)
    av, pt, dist = np.ones((b, p)), np.zeros((b, p, 3)), np.ones((b, p))
    hr, ls, br = np.zeros((b, p), bool), np.zeros((b, p)), np.zeros((b, d, 3))
    for k, f in enumerate(frames):
        n, m = f.prior_nodes.shape[0], f.det_nodes.shape[0]
        pn[k, :n], dn[k, :m], pv[k, :n], dv[k, :m] = f.prior_nodes, f.det_nodes, True, True
        av[k, :n], pt[k, :n], dist[k, :n] = f.ang_var, f.prior_t, f.distance
        hr[k, :n], ls[k, :n], br[k, :m] = f.has_range, f.log_std, f.bearings

    def t(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(a, dtype=dtype)

    return Batch(
        t(pn), t(dn), torch.as_tensor(pv), torch.as_tensor(dv), t(av), t(pt), t(dist),
        torch.as_tensor(hr), t(ls), t(br),
    )  # fmt: skip


@dataclass
class NetOutput:
    """log_p (B, P+1, D+1) log assignment; scores (B, P, D); assignment (B, P) (-1 none);
    prob (B, P); position (B, P, 3) [m]; log_var (B, P) [log m^2]; variance (B, P) [m^2]."""

    log_p: torch.Tensor
    scores: torch.Tensor
    assignment: torch.Tensor
    prob: torch.Tensor
    position: torch.Tensor
    log_var: torch.Tensor
    variance: torch.Tensor


def _last(seq: nn.Sequential) -> nn.Linear:
    layer = seq[-1]
    assert isinstance(layer, nn.Linear)
    return layer


def _mlp(sizes: list[int], norm: bool) -> nn.Sequential:
    """Linear layers with (LayerNorm +) ReLU between them, none after the last."""
    mods: list[nn.Module] = []
    for k in range(len(sizes) - 1):
        mods.append(nn.Linear(sizes[k], sizes[k + 1]))
        if k < len(sizes) - 2:
            if norm:
                mods.append(nn.LayerNorm(sizes[k + 1]))
            mods.append(nn.ReLU())
    return nn.Sequential(*mods)


class Attention(nn.Module):
    """Multi-head attention of every node over the nodes that ``mask`` allows."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.q, self.k, self.v = nn.Linear(dim, dim), nn.Linear(dim, dim), nn.Linear(dim, dim)
        self.out = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """x: (B, N, F); mask: (B, N, N) bool, [i, j] = node i attends to node j."""
        b, n, f = x.shape
        h = self.heads

        def split(t: torch.Tensor) -> torch.Tensor:
            return t.view(b, n, h, f // h).transpose(1, 2)

        q, k, v = split(self.q(x)), split(self.k(x)), split(self.v(x))
        logits = q @ k.transpose(2, 3) / math.sqrt(f // h)
        logits = logits.masked_fill(~mask[:, None], MASK_LOGIT)
        att = torch.softmax(logits, dim=-1) * mask.any(-1)[:, None, :, None]
        return self.out((att @ v).transpose(1, 2).reshape(b, n, f))


class Block(nn.Module):
    """Attention then MLP([f || message]) with a residual connection."""

    def __init__(self, dim: int, heads: int) -> None:
        super().__init__()
        self.att = Attention(dim, heads)
        self.mlp = _mlp([2 * dim, 2 * dim, dim], norm=True)
        nn.init.zeros_(_last(self.mlp).bias)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return x + self.mlp(torch.cat([x, self.att(x, mask)], dim=-1))


class MatcherNet(nn.Module):
    """Attentional GNN + Sinkhorn matcher with position and covariance heads."""

    def __init__(self, config: GnnConfig | None = None) -> None:
        super().__init__()
        self.config = c = config or GnnConfig()
        self.encoder = _mlp([NODE_DIM, *c.encoder, c.feature_dim], norm=True)
        nn.init.zeros_(_last(self.encoder).bias)
        self.blocks = nn.ModuleList(Block(c.feature_dim, c.heads) for _ in range(2 * c.layers))
        self.final = nn.Linear(c.feature_dim, c.feature_dim)
        with torch.no_grad():
            self.final.weight.mul_(0.1)
        self.bin_score = nn.Parameter(torch.tensor(float(c.bin_init)))
        self.log_c1 = nn.Parameter(torch.tensor(0.0))
        self.c2 = nn.Parameter(torch.tensor(1.0))
        self.log_s0 = nn.Parameter(torch.tensor(math.log(0.01)))
        self.pos_head = _mlp([HEAD_DIM, 32, 64, 32, 3], norm=False)
        self.cov_head = _mlp([HEAD_DIM, 32, 16, 1], norm=False)
        with torch.no_grad():
            _last(self.pos_head).weight.zero_()
            _last(self.pos_head).bias.zero_()
            _last(self.cov_head).bias.fill_(math.log(0.01))

    def scores(self, batch: Batch) -> torch.Tensor:
        """(B, P, D) pre-Sinkhorn scores."""
        p = batch.prior_nodes.shape[1]
        x = torch.cat([batch.prior_nodes, batch.det_nodes], dim=1)
        valid = torch.cat([batch.prior_valid, batch.det_valid], dim=1)
        n = x.shape[1]
        is_prior = torch.arange(n) < p
        same = is_prior[:, None] == is_prior[None, :]
        both = valid[:, :, None] & valid[:, None, :]
        masks = (both & same[None], both & ~same[None])
        f = self.encoder(x)
        for k, block in enumerate(self.blocks):
            f = block(f, masks[k % 2])
        g = self.final(f)
        dot = g[:, :p] @ g[:, p:].transpose(1, 2) / math.sqrt(self.config.feature_dim)
        b_p = batch.prior_nodes[..., :3]
        cos = b_p @ batch.det_nodes[..., :3].transpose(1, 2)
        s2 = batch.ang_var + torch.exp(2.0 * self.log_s0)
        geo = torch.exp(self.log_c1) * (cos - 1.0) / s2[:, :, None]
        return dot + geo - self.c2 * torch.log(s2)[:, :, None]

    def forward(self, batch: Batch) -> NetOutput:
        c = self.config
        s = self.scores(batch)
        log_p = log_assignment(
            s, self.bin_score, batch.prior_valid, batch.det_valid, c.sinkhorn_iters
        )
        assignment, _ = mutual_matches(log_p, batch.prior_valid, batch.det_valid, c.match_threshold)
        b, p, d = s.shape
        if d == 0:
            best = torch.zeros(b, p, dtype=torch.long)
            prob = torch.zeros(b, p, dtype=s.dtype)
            b_best = torch.zeros(b, p, 3, dtype=s.dtype)
            spread = torch.zeros(b, p, dtype=s.dtype)
        else:
            prob, best = log_p[:, :p, :d].max(dim=2)
            prob = prob.exp()
            b_best = torch.gather(batch.bearings, 1, best[:, :, None].expand(b, p, 3))
            soft = torch.softmax(s.masked_fill(~batch.det_valid[:, None, :], MASK_LOGIT), dim=2)
            soft = soft * batch.det_valid.any(1)[:, None, None]
            mean = soft @ batch.bearings
            mean = mean / torch.clamp(mean.norm(dim=2, keepdim=True), min=1e-9)
            dev = (batch.bearings[:, None, :, :] - mean[:, :, None, :]).norm(dim=3)
            spread = (soft * dev).sum(2)
        raw = batch.distance[:, :, None] * b_best
        h = torch.cat(
            [
                raw / POSITION_SCALE_M,
                batch.prior_t / POSITION_SCALE_M,
                spread[:, :, None],
                prob[:, :, None],
                batch.has_range[:, :, None].to(s.dtype),
                batch.log_std[:, :, None] / 3.0,
            ],
            dim=2,
        )
        pos = raw + self.pos_head(h)
        log_var = torch.clamp(self.cov_head(h)[..., 0], MIN_LOG_VAR, MAX_LOG_VAR)
        matched = assignment >= 0
        position = torch.where(matched[:, :, None], pos, batch.prior_t)
        variance = torch.where(matched, log_var.exp(), torch.full_like(log_var, MAX_LOG_VAR).exp())
        return NetOutput(log_p, s, assignment, prob, position, log_var, variance)


def export_weights(net: MatcherNet) -> dict[str, np.ndarray]:
    """The state dict as float64 numpy arrays (what :mod:`estimator.matching.learned` loads)."""
    return {k: v.detach().cpu().double().numpy() for k, v in net.state_dict().items()}


def import_weights(net: MatcherNet, weights: dict[str, np.ndarray]) -> None:
    """Load numpy arrays written by :func:`export_weights` into ``net`` (strict)."""
    state = {k: torch.as_tensor(np.asarray(v)) for k, v in weights.items()}
    net.load_state_dict(state, strict=True)
