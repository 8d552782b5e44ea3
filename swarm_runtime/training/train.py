"""``swarm train``: train the learned matcher end to end, export the agents' weights.

Stages (each resumable from its checkpoints):

1. ``paper``: paper-style priors (:func:`~swarm_runtime.training.data.paper_samples`).
2. ``finetune``: test-time priors from lockstep runs of the training scenes with the
   stage-1 model in every agent, mixed 1:1 with stage-1 samples.

Loss = match + w_ml * ML + w_pos * position + w_pose * pose, where match is the negative
log-likelihood of the true assignment under the Sinkhorn plan (dustbins for fakes and
unseen neighbours), ML the Gaussian negative log-likelihood of the matched positions
under the predicted isotropic variance, position a Huber loss on the matched positions
and pose a Huber loss on the positions after the differentiable PGO
(:func:`estimator.pgo.torch_pgo.solve_positions`) that fuses prior, match and range.

Outputs in ``out``: ``learned-v1.npz`` (what the agents load), ``model_card.json``,
``history.json``, ``loss.png`` and ``checkpoints/``.
"""

from __future__ import annotations

import json
import pickle
import platform
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from estimator.matching.gnn import Batch, MatcherNet, collate, export_weights
from estimator.matching.learned import DEFAULT_WEIGHTS, LearnedMatcher, save_weights
from estimator.metrics import spearman
from estimator.pgo.torch_pgo import solve_positions
from swarm_runtime.training.config import TrainConfig
from swarm_runtime.training.data import (
    DRONE_COUNTS,
    SEED_BASE,
    Sample,
    closed_loop_samples,
    paper_samples,
    training_scenes,
)

UWB_SIGMA_M = 0.05  # [m] the range std the agents' PGO assumes


@dataclass
class Targets:
    """gt_col (B, P): true detection of each prior, D = none; gt_row (B, D): true prior of
    each detection, P = fake; truth (B, P, 3) [m]; prior_std (B, P) [m]; ranges (B, P)
    [m] (0 where none); ranged (B, P) bool."""

    gt_col: torch.Tensor
    gt_row: torch.Tensor
    truth: torch.Tensor
    prior_std: torch.Tensor
    ranges: torch.Tensor
    ranged: torch.Tensor


def make_batch(samples: list[Sample]) -> tuple[Batch, Targets]:
    """Collate samples and their labels."""
    batch = collate([s.features for s in samples])
    b, p, d = len(samples), batch.prior_valid.shape[1], batch.det_valid.shape[1]
    gt_col = np.full((b, p), d, dtype=np.int64)
    gt_row = np.full((b, d), p, dtype=np.int64)
    truth, std = np.zeros((b, p, 3)), np.ones((b, p))
    ranges, ranged = np.zeros((b, p)), np.zeros((b, p), bool)
    for k, s in enumerate(samples):
        n = s.truth.shape[0]
        for j, lab in enumerate(s.labels):
            gt_row[k, j] = lab if lab >= 0 else p
            if lab >= 0:
                gt_col[k, lab] = j
        truth[k, :n], std[k, :n] = s.truth, s.prior_std
        ok = np.isfinite(s.ranges)
        ranges[k, :n], ranged[k, :n] = np.where(ok, s.ranges, 0.0), ok
    f = torch.float32
    return batch, Targets(
        torch.as_tensor(gt_col), torch.as_tensor(gt_row), torch.as_tensor(truth, dtype=f),
        torch.as_tensor(std, dtype=f), torch.as_tensor(ranges, dtype=f), torch.as_tensor(ranged),
    )  # fmt: skip


def _huber(x: torch.Tensor, delta: float) -> torch.Tensor:
    return torch.where(x <= delta, 0.5 * x * x, delta * (x - 0.5 * delta))


def losses(net: MatcherNet, batch: Batch, tg: Targets, cfg: TrainConfig) -> dict[str, torch.Tensor]:
    """The four loss terms and their weighted total (scalars)."""
    out = net(batch)
    lp = out.log_p
    rows = torch.gather(lp[:, :-1, :], 2, tg.gt_col[:, :, None])[..., 0]
    cols = torch.gather(lp[:, :, :-1], 1, tg.gt_row[:, None, :])[:, 0, :]
    n_terms = batch.prior_valid.sum() + batch.det_valid.sum()
    fake = batch.det_valid & (tg.gt_row == lp.shape[1] - 1)
    match = -(rows[batch.prior_valid].sum() + cols[fake].sum()) / torch.clamp(n_terms, min=1)
    matched = out.assignment >= 0
    raw_pos = torch.where(matched[:, :, None], out.position, tg.truth)
    err = torch.linalg.vector_norm(raw_pos - tg.truth, dim=2)
    m = matched.sum().clamp(min=1)
    ml = (0.5 * (err**2 / out.log_var.exp() + 3.0 * out.log_var))[matched].sum() / m
    pos = _huber(err, 0.5)[matched].sum() / m
    t_opt = solve_positions(
        batch.prior_t,
        tg.prior_std,
        out.position,
        out.log_var.exp().sqrt(),
        matched,
        tg.ranges,
        UWB_SIGMA_M,
        tg.ranged,
        iters=3,
    )
    e_opt = torch.linalg.vector_norm(t_opt - tg.truth, dim=2)
    pose = _huber(e_opt, 1.0)[batch.prior_valid].sum() / batch.prior_valid.sum().clamp(min=1)
    total = match + cfg.w_ml * ml + cfg.w_pos * pos + cfg.w_pose * pose
    return {"total": total, "match": match, "ml": ml, "position": pos, "pose": pose}


@torch.no_grad()
def evaluate(net: MatcherNet, samples: list[Sample], batch_size: int = 128) -> dict[str, float]:
    """Match precision/recall/F1 and calibration of the matched positions."""
    net.eval()
    tp = fp = fn = 0
    nees: list[np.ndarray] = []
    errs: list[np.ndarray] = []
    var: list[np.ndarray] = []
    correct_all: list[np.ndarray] = []
    for k in range(0, len(samples), batch_size):
        chunk = samples[k : k + batch_size]
        batch, tg = make_batch(chunk)
        out = net(batch)
        d = batch.det_valid.shape[1]
        a = out.assignment
        visible = (tg.gt_col < d) & batch.prior_valid
        matched = a >= 0
        correct = matched & (a == tg.gt_col)
        tp += int(correct.sum())
        fp += int((matched & ~correct).sum())
        fn += int((visible & ~correct).sum())
        e = torch.linalg.vector_norm(out.position - tg.truth, dim=2)
        errs.append(e[matched].numpy())
        var.append(out.variance[matched].numpy())
        nees.append((e**2 / out.variance / 3.0)[matched].numpy())
        correct_all.append(correct[matched].numpy())
    net.train()
    p = tp / max(tp + fp, 1)
    r = tp / max(tp + fn, 1)
    e_all, v_all, n_all = np.concatenate(errs), np.concatenate(var), np.concatenate(nees)
    c_all = np.concatenate(correct_all)
    return {
        "precision": p,
        "recall": r,
        "f1": 2 * p * r / max(p + r, 1e-12),
        "rmse_correct_m": float(np.sqrt(np.mean(e_all[c_all] ** 2)))
        if c_all.any()
        else float("nan"),
        "nees_mean_matched": float(np.mean(n_all)) if n_all.size else float("nan"),
        "nees_mean_correct": float(np.mean(n_all[c_all])) if c_all.any() else float("nan"),
        "spearman_err_var": spearman(e_all, v_all),
    }


def _batches(samples: list[Sample], size: int, rng: np.random.Generator) -> Iterator[list[Sample]]:
    """Shuffled batches of samples with the same prior count (little padding)."""
    groups: dict[int, list[int]] = {}
    for k, s in enumerate(samples):
        groups.setdefault(s.truth.shape[0], []).append(k)
    chunks: list[list[int]] = []
    for idx in groups.values():
        perm = rng.permutation(idx)
        chunks += [list(perm[k : k + size]) for k in range(0, len(perm) - size + 1, size)]
    for c in rng.permutation(len(chunks)):
        yield [samples[int(i)] for i in chunks[int(c)]]


def _cached(path: Path, build: Callable[[], list[Sample]]) -> list[Sample]:
    if path.is_file():
        with open(path, "rb") as f:
            data: list[Sample] = pickle.load(f)
        return data
    data = build()
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(data, f)
    tmp.replace(path)
    return data


class Trainer:
    """Runs the stages with checkpoints in ``out/checkpoints`` (resumable)."""

    def __init__(self, cfg: TrainConfig, out: Path, progress: Any = None) -> None:
        self.cfg, self.out, self.progress = cfg, out, progress
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
        (out / "data").mkdir(exist_ok=True)
        torch.manual_seed(cfg.seed)
        torch.set_num_threads(cfg.threads)
        self.net = MatcherNet(cfg.net)
        self.opt = torch.optim.AdamW(
            self.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay
        )
        self.history: list[dict[str, Any]] = []
        self.calibration: dict[str, float] = {}
        self.done: set[tuple[str, int]] = set()
        self.rng = np.random.default_rng(cfg.seed)
        self.t_start = time.perf_counter()
        self.elapsed_before = 0.0

    # -- checkpoints -------------------------------------------------------------------
    def _ckpt(self) -> Path:
        return self.out / "checkpoints" / "last.pt"

    def save(self) -> None:
        state = {
            "net": self.net.state_dict(),
            "opt": self.opt.state_dict(),
            "history": self.history,
            "done": sorted(self.done),
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "config": self.cfg.to_dict(),
            "elapsed_s": self.elapsed(),
            "calibration": self.calibration,
        }
        tmp = self._ckpt().with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(self._ckpt())

    def resume(self) -> bool:
        """Load the last checkpoint if there is one; True if loaded."""
        if not self._ckpt().is_file():
            return False
        state = torch.load(self._ckpt(), weights_only=False)
        if state["config"] != self.cfg.to_dict():
            raise ValueError(
                f"{self._ckpt()}: checkpoint was made with another configuration; "
                "use a new --out directory or the same options"
            )
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])
        self.history = state["history"]
        self.done = {(str(x[0]), int(x[1])) for x in state["done"]}
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        self.elapsed_before = float(state["elapsed_s"])
        self.calibration = dict(state.get("calibration", {}))
        return True

    def elapsed(self) -> float:
        return self.elapsed_before + time.perf_counter() - self.t_start

    # -- data --------------------------------------------------------------------------
    def paper_data(self) -> tuple[list[Sample], list[Sample]]:
        c = self.cfg
        scenes = training_scenes(c.train_scenes + c.val_scenes, c.scene_duration_s, 0, c.drones)

        def build(sc: list[Any], seed: int) -> Callable[[], list[Sample]]:
            def run() -> list[Sample]:
                rng = np.random.default_rng(seed)
                stride = c.frame_stride
                return [s for scene in sc for s in paper_samples(scene, rng, stride)]

            return run

        train = _cached(self.out / "data" / "paper-train.pkl", build(scenes[: c.train_scenes], 1))
        val = _cached(self.out / "data" / "paper-val.pkl", build(scenes[c.train_scenes :], 2))
        return train, val

    def finetune_data(self) -> tuple[list[Sample], list[Sample]]:
        c = self.cfg
        weights = self.out / "checkpoints" / "stage1.npz"
        if not (self.out / "data" / "finetune-train.pkl").is_file():
            save_weights(weights, export_weights(self.net), c.net.to_dict())
        scenes = training_scenes(c.finetune_scenes, c.scene_duration_s, 500, c.drones)
        val_scenes = training_scenes(max(1, c.val_scenes // 2), c.scene_duration_s, 900, c.drones)

        def build(sc: list[Any]) -> Callable[[], list[Sample]]:
            def run() -> list[Sample]:
                out: list[Sample] = []
                for k, scene in enumerate(sc):
                    self._note(f"closed-loop scene {k + 1}/{len(sc)} ({scene.n_drones} drones)")
                    out += closed_loop_samples(scene, lambda: LearnedMatcher(weights))
                return out

            return run

        train = _cached(self.out / "data" / "finetune-train.pkl", build(scenes))
        val = _cached(self.out / "data" / "finetune-val.pkl", build(val_scenes))
        return train, val

    def _note(self, text: str) -> None:
        if self.progress is not None:
            self.progress.console.print(text)

    # -- training ----------------------------------------------------------------------
    def run_stage(self, stage: str, train: list[Sample], val: list[Sample], epochs: int) -> None:
        c = self.cfg
        steps_per_epoch = sum(1 for _ in _batches(train, c.batch_size, np.random.default_rng(0)))
        if c.max_steps:
            steps_per_epoch = min(steps_per_epoch, c.max_steps)
        total = epochs * steps_per_epoch
        sched_lr = np.concatenate(
            [np.linspace(c.lr * 0.1, c.lr, max(1, total // 20)), np.full(total, c.lr)]
        )[:total]
        sched_lr = sched_lr * (0.5 * (1 + np.cos(np.pi * np.arange(total) / max(total, 1))) + 0.05)
        task = None
        if self.progress is not None:
            task = self.progress.add_task(f"{stage}", total=total)
        step = 0
        for epoch in range(epochs):
            if (stage, epoch) in self.done:
                step += steps_per_epoch
                if task is not None:
                    self.progress.update(task, completed=step)
                continue
            sums: dict[str, float] = {}
            for k, samples in enumerate(_batches(train, c.batch_size, self.rng)):
                if k >= steps_per_epoch:
                    break
                for g in self.opt.param_groups:
                    g["lr"] = float(sched_lr[min(step, total - 1)])
                batch, tg = make_batch(samples)
                terms = losses(self.net, batch, tg, c)
                self.opt.zero_grad()
                terms["total"].backward()
                torch.nn.utils.clip_grad_norm_(self.net.parameters(), 5.0)
                self.opt.step()
                for name, v in terms.items():
                    sums[name] = sums.get(name, 0.0) + float(v.detach())
                step += 1
                if task is not None:
                    self.progress.update(
                        task,
                        completed=step,
                        description=f"{stage} loss {float(terms['total'].detach()):.3f}",
                    )
            n = max(1, steps_per_epoch)
            record = {"stage": stage, "epoch": epoch, "elapsed_s": self.elapsed()}
            record.update({f"train_{k}": v / n for k, v in sums.items()})
            record.update({f"val_{k}": v for k, v in evaluate(self.net, val).items()})
            record["val_loss"] = self.val_loss(val)
            self.history.append(record)
            self.done.add((stage, epoch))
            self.save()
            self._note(
                f"{stage} epoch {epoch + 1}/{epochs}: train {record['train_total']:.4f} "
                f"val {record['val_loss']:.4f} F1 {record['val_f1']:.4f} "
                f"NEES {record['val_nees_mean_correct']:.2f}"
            )

    @torch.no_grad()
    def val_loss(self, val: list[Sample]) -> float:
        self.net.eval()
        tot, n = 0.0, 0
        for k in range(0, len(val), 128):
            batch, tg = make_batch(val[k : k + 128])
            tot += float(losses(self.net, batch, tg, self.cfg)["total"]) * len(val[k : k + 128])
            n += len(val[k : k + 128])
        self.net.train()
        return tot / max(n, 1)

    def train(self) -> dict[str, Any]:
        c = self.cfg
        self._note("generating paper-style training frames")
        train, val = self.paper_data()
        self.run_stage("paper", train, val, c.epochs_paper)
        val_ft: list[Sample] = []
        if c.epochs_finetune > 0 and c.finetune_scenes > 0:
            ft, val_ft = self.finetune_data()
            k = min(len(train), len(ft))
            mix = ft + [train[int(i)] for i in self.rng.permutation(len(train))[:k]]
            self.run_stage("finetune", mix, val_ft, c.epochs_finetune)
        self.calibrate(val_ft or val)
        return self.export(val, val_ft)

    @torch.no_grad()
    def calibrate(self, val: list[Sample]) -> None:
        """Scale the predicted variances so that their mean e^T S^-1 e / 3 over the
        validation split's correct matches is 1 (temperature scaling, once).

        The ML loss alone would calibrate them, but the pose loss through the PGO pulls
        them up (measured: about 0.37 on the paper-prior validation split after stage 1).
        The factor is folded into the covariance head's last bias.
        """
        if ("calibrate", 0) in self.done:
            return
        before = evaluate(self.net, val)["nees_mean_correct"]
        if np.isfinite(before) and before > 0:
            head = self.net.cov_head[-1]
            assert isinstance(head, torch.nn.Linear)
            head.bias.add_(float(np.log(before)))
        after = evaluate(self.net, val)["nees_mean_correct"]
        self.calibration = {"nees_before": before, "nees_after": after, "factor": before}
        self._note(f"variance calibration on validation: NEES {before:.3f} -> {after:.3f}")
        self.done.add(("calibrate", 0))
        self.save()

    def export(self, val: list[Sample], val_ft: list[Sample]) -> dict[str, Any]:
        c = self.cfg
        path = self.out / DEFAULT_WEIGHTS
        save_weights(path, export_weights(self.net), c.net.to_dict())
        card = {
            "model": "learned matcher (attentional GNN + Sinkhorn, position and variance heads)",
            "weights": path.name,
            "command": " ".join(["swarm train", f"--out {self.out}", *_cli_args(c)]),
            "config": c.to_dict(),
            "data": {
                "generator": "swarm_runtime.training.data (this project's simulator)",
                "drone_counts": list(c.drones) or sorted(set(DRONE_COUNTS)),
                "paper_scene_seeds": [SEED_BASE, SEED_BASE + c.train_scenes + c.val_scenes - 1],
                "finetune_scene_seeds": [SEED_BASE + 500, SEED_BASE + 500 + c.finetune_scenes - 1],
                "val_scene_seeds": [SEED_BASE + c.train_scenes, SEED_BASE + 900],
            },
            "parameters": int(sum(p.numel() for p in self.net.parameters())),
            "weights_bytes": path.stat().st_size,
            "training_time_s": round(self.elapsed(), 1),
            "machine": f"{platform.machine()}, {c.threads} torch threads",
            "variance_calibration": self.calibration,
            "validation_paper_priors": evaluate(self.net, val),
            "validation_test_time_priors": evaluate(self.net, val_ft) if val_ft else None,
            "torch": torch.__version__,
        }
        (self.out / "model_card.json").write_text(json.dumps(card, indent=2) + "\n")
        (self.out / "history.json").write_text(json.dumps(self.history, indent=2) + "\n")
        plot_history(self.history, self.out / "loss.png")
        return card


def _cli_args(c: TrainConfig) -> list[str]:
    d = TrainConfig()
    args = []
    names = (
        "train_scenes",
        "val_scenes",
        "finetune_scenes",
        "scene_duration_s",
        "frame_stride",
        "epochs_paper",
        "epochs_finetune",
        "batch_size",
        "lr",
        "seed",
        "threads",
        "max_steps",
    )
    for name in names:
        if getattr(c, name) != getattr(d, name):
            args.append(f"--{name.replace('_', '-')} {getattr(c, name)}")
    if c.drones:
        args.append("--drones " + " ".join(str(n) for n in c.drones))
    return args


def plot_history(history: list[dict[str, Any]], path: Path) -> None:
    """Train and validation loss per epoch, and validation F1, as a PNG."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.8), layout="constrained")
    ax, ax2 = fig.subplots(1, 2)
    x = np.arange(1, len(history) + 1)
    ax.plot(x, [h["train_total"] for h in history], "o-", label="train")
    ax.plot(x, [h["val_loss"] for h in history], "s-", label="validation")
    ax.set_xlabel("epoch (both stages)")
    ax.set_ylabel("loss")
    ax.set_yscale("symlog", linthresh=0.1)
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax2.plot(x, [h["val_f1"] for h in history], "o-", color="C2")
    ax2.set_xlabel("epoch (both stages)")
    ax2.set_ylabel("validation match F1")
    ax2.grid(True, alpha=0.3)
    stages = [h["stage"] for h in history]
    if "finetune" in stages:
        b = stages.index("finetune") + 0.5
        for a in (ax, ax2):
            a.axvline(b, color="gray", ls="--", lw=1)
    fig.suptitle("swarm train: learned matcher")
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, format="png", dpi=100)
    tmp.replace(path)


def install(out: Path, target: Path) -> None:
    """Copy the trained weights and model card into ``target`` (the package weights dir)."""
    target.mkdir(parents=True, exist_ok=True)
    for name in (DEFAULT_WEIGHTS, "model_card.json", "loss.png"):
        shutil.copy2(out / name, target / name)
