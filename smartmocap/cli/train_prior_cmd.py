"""Train the motion prior (SmartMocap's motion VAE) or the pose prior (VPoser-style VAE).

  smartmocap train-prior --config configs/prior/cpu.yaml --data data/bandai_processed --out runs/motion_cpu
  smartmocap train-prior --config configs/prior/cpu.yaml --data D1 D2 --set kl_max=0.01 --set log_every=20
  smartmocap train-prior --resume runs/motion_cpu/last.pt --epochs 80
  torchrun --nproc_per_node 8 -m smartmocap.cli.main train-prior --config configs/prior/paper.yaml \\
      --data /data/amass_processed --device cuda --out runs/motion_paper

--data is one or more folders of processed AMASS-layout .npz clips (smartmocap import-bvh /
import-amass). The run directory gets config.yaml (the resolved config), log.csv, loss.png,
last.pt, best.pt and weights.pt (the best checkpoint without optimizer state, what
MotionVAE.load / PoseVAE.load read). Precedence, lowest first: the config file (with --resume
alone: the checkpoint's own config), the option flags, --set KEY=VALUE (any config key;
--help-config lists them all). A NaN/inf loss stops training with the epoch, step and batch
that produced it (exit status 1).
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "train the motion prior or the pose prior on a folder of processed clips"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from smartmocap.priors.train_config import TrainConfig

    add_training_arguments(p, TrainConfig, "YAML config (configs/prior/cpu.yaml, paper.yaml, pose.yaml)", "items")


def add_training_arguments(p: argparse.ArgumentParser, cls: type, config_help: str, items: str) -> None:
    """The options every training command has (``cls``: its config class; ``items``: what a batch holds)."""
    from smartmocap import config

    config.add_arguments(p, cls, config_help=config_help)
    field = config.add_field_argument
    field(p, cls, "data", "--data", help="folder(s) of processed .npz clips")
    field(p, cls, "out", "--out", help="run directory (with --resume: default the checkpoint's folder)")
    field(p, cls, "device", "--device", help="cpu | cuda | cuda:N (under torchrun: each rank's local GPU)")
    field(p, cls, "epochs", "--epochs", help="total number of epochs")
    field(p, cls, "batch_size", "--batch-size", help=f"{items} per step and process")
    field(p, cls, "lr", "--lr", help="peak learning rate")
    field(p, cls, "max_steps", "--max-steps", help="stop after this many steps in total (smoke tests)")
    field(p, cls, "seed", "--seed")
    field(p, cls, "progress", "--no-progress", const=False, help="no progress bar")
    p.add_argument("--resume", type=Path, help="continue from a checkpoint (last.pt) in its run directory")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier run in the run directory")


def resolve_config(args: argparse.Namespace, kind: str | None = None, what: str = "configs/prior/<name>.yaml"):
    """Config file (or the resumed checkpoint's config) + flags + ``--set`` -> the command's config.
    ``kind``: the checkpoint kind ``--resume`` must hold (None: any prior)."""
    from smartmocap import config
    from smartmocap.errors import InputError
    from smartmocap.train.checkpoint import load_checkpoint

    base, implied = None, {}
    if args.resume is not None:
        ckpt = load_checkpoint(args.resume)
        if kind is not None and ckpt["kind"] != kind:
            raise InputError(args.resume, f"checkpoint holds a {ckpt['kind']}, not a {kind}")
        implied = {"out": str(args.resume.parent), "max_steps": 0}  # a resumed smoke run goes on to the end
        if args.config is None:
            base = ckpt["config"]
    elif args.config is None:
        raise InputError(None, f"give --config {what} (or --resume a checkpoint)")
    cfg = config.resolve(args, base=base, base_source=args.resume, implied=implied)
    cfg.validate(args.config or args.resume)
    return cfg


def run(args: argparse.Namespace) -> int:
    from smartmocap.priors.train import train_prior

    return run_training(resolve_config(args), args, train_prior)


def run_training(cfg, args: argparse.Namespace, train) -> int:
    """Run ``train(cfg, resume=..., overwrite=...)``: exit status 1 with the message on a NaN/inf
    loss; rank 0 names the files it wrote."""
    import os
    import sys

    from smartmocap.train.loop import NonFiniteLossError

    try:
        run_dir = train(cfg, resume=args.resume, overwrite=args.overwrite)
    except NonFiniteLossError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"wrote {run_dir / 'weights.pt'} (log: {run_dir / 'log.csv'}, curves: {run_dir / 'loss.png'})")
    return 0
