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

HELP = "train the keypoint-to-body regressor on random views of processed mocap clips"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from smartmocap.cli.train_prior_cmd import add_training_arguments
    from smartmocap.regressor.train import RegressorTrainConfig

    add_training_arguments(p, RegressorTrainConfig, "YAML config (configs/regressor/cpu.yaml)", "windows")


def resolve_config(args: argparse.Namespace):
    """Config file (or the resumed checkpoint's config) + flags + ``--set`` -> RegressorTrainConfig."""
    from smartmocap.cli.train_prior_cmd import resolve_config as resolve_training_config

    return resolve_training_config(args, kind="keypoint_regressor", what="configs/regressor/<name>.yaml")


def run(args: argparse.Namespace) -> int:
    from smartmocap.cli.train_prior_cmd import run_training
    from smartmocap.regressor.train import train_regressor

    return run_training(resolve_config(args), args, train_regressor)
