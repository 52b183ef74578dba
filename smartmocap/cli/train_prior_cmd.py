"""Train the motion prior (SmartMocap's motion VAE) or the pose prior (VPoser-style VAE).

  smartmocap train-prior --config configs/prior/cpu.yaml --data data/bandai_processed --out runs/motion_cpu
  smartmocap train-prior --resume runs/motion_cpu/last.pt --epochs 80
  torchrun --nproc_per_node 8 -m smartmocap.cli.main train-prior --config configs/prior/paper.yaml \\
      --data /data/amass_processed --device cuda --out runs/motion_paper

--data is a folder of processed AMASS-layout .npz clips (smartmocap import-bvh / import-amass).
The run directory gets config.yaml, log.csv, loss.png, last.pt, best.pt and weights.pt (the best
checkpoint without optimizer state, what MotionVAE.load / PoseVAE.load read). Command-line
options override the config file. With --resume alone, the checkpoint's own config is used.
A NaN/inf loss stops training with the epoch, step and batch that produced it (exit status 1).
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "train the motion prior or the pose prior on a folder of processed clips"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="YAML config (configs/prior/cpu.yaml, paper.yaml, pose.yaml)")
    p.add_argument("--data", type=str, help="folder of processed .npz clips (overrides the config's data)")
    p.add_argument("--out", type=str, help="run directory (default: the config's out; with --resume: the checkpoint's folder)")
    p.add_argument("--device", type=str, help="cpu | cuda | cuda:N (under torchrun: each rank's local GPU)")
    p.add_argument("--resume", type=Path, help="continue from a checkpoint (last.pt) in its run directory")
    p.add_argument("--epochs", type=int, help="total number of epochs (override)")
    p.add_argument("--batch-size", type=int, help="items per step and process (override)")
    p.add_argument("--lr", type=float, help="peak learning rate (override)")
    p.add_argument("--max-steps", type=int, help="stop after this many steps in total (smoke tests)")
    p.add_argument("--seed", type=int, help="seed (override)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier run in the run directory")


def resolve_config(args: argparse.Namespace):
    """Config file (or the resumed checkpoint's config) + command-line overrides -> TrainConfig."""
    from smartmocap.errors import InputError
    from smartmocap.priors.checkpoint import load_checkpoint
    from smartmocap.priors.train import config_from_dict, load_config

    overrides = {"data": args.data, "out": args.out, "device": args.device, "epochs": args.epochs,
                 "batch_size": args.batch_size, "lr": args.lr, "max_steps": args.max_steps, "seed": args.seed}
    if args.no_progress:
        overrides["progress"] = False
    if args.resume is not None:
        ckpt = load_checkpoint(args.resume)
        if args.out is None:
            overrides["out"] = str(args.resume.parent)
        if args.max_steps is None:
            overrides["max_steps"] = 0
        if args.config is not None:
            return load_config(args.config, overrides)
        base = dict(ckpt["config"])
        base.update({k: v for k, v in overrides.items() if v is not None})
        return config_from_dict(base, args.resume)
    if args.config is None:
        raise InputError(None, "give --config configs/prior/<name>.yaml (or --resume a checkpoint)")
    return load_config(args.config, overrides)


def run(args: argparse.Namespace) -> int:
    import os
    import sys

    from smartmocap.priors.train import NonFiniteLossError, train_prior

    cfg = resolve_config(args)
    try:
        run_dir = train_prior(cfg, resume=args.resume, overwrite=args.overwrite)
    except NonFiniteLossError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"wrote {run_dir / 'weights.pt'} (log: {run_dir / 'log.csv'}, curves: {run_dir / 'loss.png'})")
    return 0
