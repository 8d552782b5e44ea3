"""The ``swarm train`` subcommand (argument parsing only; the work is in train.py)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from estimator.matching.learned import default_weights_path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``swarm train`` on the CLI's subparsers."""
    from swarm_runtime.training.config import TrainConfig

    d = TrainConfig()
    t = sub.add_parser(
        "train",
        help="train the learned matcher (simulated data, CPU) and export its weights",
        description="Train the learned matcher on frames from this project's simulator "
        "(seeds disjoint from the shipped scenarios), then write learned-v1.npz, "
        "model_card.json, history.json and loss.png to --out. Rerunning with the same "
        "--out resumes from the last checkpoint.",
    )
    t.add_argument("--out", type=Path, default=Path("runs/train"), help="output directory")
    for name, help_ in (
        ("train_scenes", "scenes for the paper-prior stage"),
        ("val_scenes", "validation scenes"),
        ("finetune_scenes", "scenes for the test-time-prior stage (closed-loop runs)"),
        ("frame_stride", "paper-prior stage: use every k-th frame"),
        ("epochs_paper", "epochs of the paper-prior stage"),
        ("epochs_finetune", "epochs of the fine-tuning stage (0 = skip it)"),
        ("batch_size", "frames per step"),
        ("seed", "seed of initialization and shuffling"),
        ("threads", "torch threads"),
        ("max_steps", "cap on steps per epoch (0 = none; for smoke tests)"),
    ):
        t.add_argument(
            f"--{name.replace('_', '-')}", type=int, default=getattr(d, name), help=help_
        )
    t.add_argument("--lr", type=float, default=d.lr, help="peak learning rate (AdamW)")
    t.add_argument(
        "--scene-duration-s",
        type=float,
        default=d.scene_duration_s,
        help="length of each scene [s]",
    )
    t.add_argument(
        "--drones",
        type=int,
        nargs="+",
        default=[],
        metavar="N",
        help="train on scenes of these drone counts only (default: a mix of 4 to 16)",
    )
    t.add_argument(
        "--install",
        action="store_true",
        help=f"copy the weights and model card into the package ({default_weights_path().parent})",
    )
    t.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from swarm_runtime.training.config import TrainConfig
    from swarm_runtime.training.train import Trainer, install

    cfg = TrainConfig(
        train_scenes=args.train_scenes,
        val_scenes=args.val_scenes,
        finetune_scenes=args.finetune_scenes,
        epochs_paper=args.epochs_paper,
        epochs_finetune=args.epochs_finetune,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        threads=args.threads,
        max_steps=args.max_steps,
        frame_stride=args.frame_stride,
        scene_duration_s=args.scene_duration_s,
        drones=tuple(args.drones),
    )
    if any(not 2 <= n <= 64 for n in cfg.drones):
        print(f"error: swarm train: --drones must be between 2 and 64, got {args.drones}",
              file=sys.stderr)  # fmt: skip
        return 2
    for name in ("train_scenes", "val_scenes", "epochs_paper", "batch_size", "threads",
                 "frame_stride", "scene_duration_s"):  # fmt: skip
        if not getattr(cfg, name) >= 1:
            flag = name.replace("_", "-")
            print(f"error: swarm train: --{flag} must be >= 1, got {getattr(cfg, name)}",
                  file=sys.stderr)  # fmt: skip
            return 2
    progress = Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()
    )
    with progress:
        trainer = Trainer(cfg, args.out, progress)
        try:
            if trainer.resume():
                progress.console.print(f"resumed from {args.out / 'checkpoints' / 'last.pt'}")
        except ValueError as exc:
            print(f"error: swarm train: {exc}", file=sys.stderr)
            return 2
        card = trainer.train()
    v = card["validation_test_time_priors"] or card["validation_paper_priors"]
    print(
        f"trained in {card['training_time_s']:.0f} s: validation F1 {v['f1']:.4f}, "
        f"NEES {v['nees_mean_correct']:.2f}; weights {args.out / card['weights']}"
    )
    if args.install:
        install(args.out, default_weights_path().parent)
        print(f"installed into {default_weights_path().parent}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="swarm")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    rc: int = args.func(args)
    return rc
