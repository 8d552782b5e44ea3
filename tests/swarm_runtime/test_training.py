"""Training data and the training loop of the learned matcher (short smoke runs only)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator.matching.simple import SimpleMatcher
from swarm_runtime.scenario import load_scenario
from swarm_runtime.training.config import TrainConfig
from swarm_runtime.training.data import (
    SEED_BASE,
    closed_loop_samples,
    paper_samples,
    training_scenes,
)
from swarm_runtime.training.train import Trainer, _batches, losses, make_batch

ROOT = Path(__file__).resolve().parents[2]


def test_training_seeds_are_disjoint_from_every_shipped_scenario() -> None:
    shipped = {load_scenario(p).seed for p in (ROOT / "scenarios").glob("*.yaml")}
    assert shipped and max(shipped) < SEED_BASE
    scenes = training_scenes(30) + training_scenes(10, start=500) + training_scenes(2, start=900)
    assert all(s.seed >= SEED_BASE for s in scenes)
    assert len({s.seed for s in scenes}) == len(scenes)
    assert {s.n_drones for s in scenes} >= {4, 8, 16}


def test_paper_samples_label_each_detection_with_its_neighbour() -> None:
    scene = training_scenes(1)[0]
    samples = paper_samples(scene, np.random.default_rng(0))
    assert len(samples) == (scene.n_frames - 1) * scene.n_drones
    n_real = 0
    for s in samples:
        f = s.features
        assert f.prior_nodes.shape == (scene.n_drones - 1, 7)
        for j, lab in enumerate(s.labels):
            if lab >= 0:  # a real detection points at its neighbour's true position
                u = s.truth[lab] / np.linalg.norm(s.truth[lab])
                assert float(u @ f.bearings[j]) > 0.99
                n_real += 1
    assert n_real > 100


def test_closed_loop_samples_carry_the_agents_priors() -> None:
    scene = training_scenes(1, duration_s=2.0)[0]
    samples = closed_loop_samples(scene, lambda: SimpleMatcher(0.99))
    assert len(samples) == scene.n_frames * scene.n_drones
    err = np.concatenate([np.linalg.norm(s.features.prior_t - s.truth, axis=1) for s in samples])
    assert np.isfinite(err).all() and np.median(err) < 1.0


def test_training_steps_lower_the_loss(tmp_path: Path) -> None:
    cfg = TrainConfig(threads=1, lr=1e-3)
    trainer = Trainer(cfg, tmp_path, None)
    samples = paper_samples(training_scenes(1)[0], np.random.default_rng(0))
    batch, tg = make_batch(samples[:32])
    with torch.no_grad():
        before = float(losses(trainer.net, batch, tg, cfg)["total"])
    for _ in range(25):
        trainer.opt.zero_grad()
        losses(trainer.net, batch, tg, cfg)["total"].backward()
        trainer.opt.step()
    with torch.no_grad():
        after = float(losses(trainer.net, batch, tg, cfg)["total"])
    assert after < before - 0.05, (before, after)


def test_batches_group_frames_by_neighbour_count() -> None:
    samples = [s for sc in training_scenes(3) for s in paper_samples(sc, np.random.default_rng(1))]
    batches = list(_batches(samples, 16, np.random.default_rng(0)))
    assert batches and all(len(b) == 16 for b in batches)
    assert all(len({s.truth.shape[0] for s in b}) == 1 for b in batches)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_swarm_train_cli_writes_weights_card_plot_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "train"
    cmd = [
        sys.executable, "-m", "swarm_runtime.training", "train", "--out", str(out),
        "--train-scenes", "2", "--val-scenes", "1", "--finetune-scenes", "1",
        "--epochs-paper", "2", "--epochs-finetune", "1", "--max-steps", "4", "--threads", "1",
        "--scene-duration-s", "3",
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("learned-v1.npz", "model_card.json", "history.json", "loss.png"):
        assert (out / name).is_file(), name
    card = json.loads((out / "model_card.json").read_text())
    assert card["command"].startswith("swarm train")
    assert 0.0 <= card["validation_paper_priors"]["f1"] <= 1.0
    assert card["weights_bytes"] < 5_000_000
    history = json.loads((out / "history.json").read_text())
    assert [h["stage"] for h in history] == ["paper", "paper", "finetune"]
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert again.returncode == 0 and "resumed" in again.stdout
    assert len(json.loads((out / "history.json").read_text())) == 3  # nothing retrained
    bad = subprocess.run([*cmd[:6], "--batch-size", "0"], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "--batch-size must be >= 1" in bad.stderr


def test_one_drone_count_keeps_every_other_draw_of_the_scene() -> None:
    mixed = training_scenes(6)
    eight = training_scenes(6, drones=(8,))
    assert {s.n_drones for s in eight} == {8}
    assert [s.seed for s in eight] == [s.seed for s in mixed]
    for a, b in zip(mixed, eight, strict=True):  # same world and conditions, other size
        assert a.world.forest.count == b.world.forest.count


def test_swarm_train_rejects_a_bad_drone_count(capsys: pytest.CaptureFixture[str]) -> None:
    from swarm_runtime.training.cli import main

    assert main(["train", "--drones", "1", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err
    assert "--drones" in err and len(err.strip().splitlines()) == 1
