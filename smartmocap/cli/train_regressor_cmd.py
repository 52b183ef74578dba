"""Train the keypoint-to-body regressor (the fitter's initializer) on views generated on the fly.

  smartmocap train-regressor --config configs/regressor/cpu.yaml
  smartmocap train-regressor --config configs/regressor/cpu.yaml --data data/bandai_processed --set net.width=128
  smartmocap train-regressor --resume runs/regressor_cpu/last.pt --epochs 40
  torchrun --nproc_per_node 4 -m smartmocap.cli.main train-regressor --config configs/regressor/cpu.yaml --device cuda

--data is one or more folders of processed AMASS-layout .npz clips (smartmocap import-bvh /
import-amass); the split is the priors' one (val_pool, test_clips). Each step renders a random
camera view of every window (distance, height, yaw, roll, focal, static or moving, detector
noise, drops, outliers, truncation, keypoint placement; the views.* keys). The run directory
gets config.yaml (resolved config), log.csv, loss.png, last.pt, best.pt (lowest val_score) and
weights.pt (what `smartmocap regress --weights` reads). Precedence, lowest first: the config
file (with --resume alone: the checkpoint's own config), the option flags, --set KEY=VALUE
(--help-config lists every key). A NaN/inf loss stops training with the step that produced it
(exit status 1).
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "train the keypoint-to-body regressor on random views of processed mocap clips"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from smartmocap import config
    from smartmocap.regressor.train import RegressorTrainConfig

    config.add_arguments(p, RegressorTrainConfig, config_help="YAML config (configs/regressor/cpu.yaml)")
    field = config.add_field_argument
    field(p, RegressorTrainConfig, "data", "--data", help="folder(s) of processed .npz clips")
    field(p, RegressorTrainConfig, "out", "--out", help="run directory (with --resume: default the checkpoint's folder)")
    field(p, RegressorTrainConfig, "device", "--device", help="cpu | cuda | cuda:N")
    field(p, RegressorTrainConfig, "epochs", "--epochs", help="total number of epochs")
    field(p, RegressorTrainConfig, "batch_size", "--batch-size", help="windows per step and process")
    field(p, RegressorTrainConfig, "lr", "--lr", help="peak learning rate")
    field(p, RegressorTrainConfig, "max_steps", "--max-steps", help="stop after this many steps in total")
    field(p, RegressorTrainConfig, "seed", "--seed")
    field(p, RegressorTrainConfig, "progress", "--no-progress", const=False, help="no progress bar")
    p.add_argument("--resume", type=Path, help="continue from a checkpoint (last.pt) in its run directory")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier run in the run directory")


def resolve_config(args: argparse.Namespace):
    """Config file (or the resumed checkpoint's config) + flags + ``--set`` -> RegressorTrainConfig."""
    from smartmocap.cli.train_prior_cmd import resolve_config as resolve_training_config

    return resolve_training_config(args, kind="keypoint_regressor", what="configs/regressor/<name>.yaml")


def run(args: argparse.Namespace) -> int:
    import os
    import sys

    from smartmocap.priors.train import NonFiniteLossError
    from smartmocap.regressor.train import train_regressor

    cfg = resolve_config(args)
    try:
        run_dir = train_regressor(cfg, resume=args.resume, overwrite=args.overwrite)
    except NonFiniteLossError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    if int(os.environ.get("RANK", "0")) == 0:
        print(f"wrote {run_dir / 'weights.pt'} (log: {run_dir / 'log.csv'}, curves: {run_dir / 'loss.png'})")
    return 0
