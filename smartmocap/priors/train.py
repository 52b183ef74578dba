"""Training of the motion and pose priors (``smartmocap train-prior``).

The loop is the shared one (:mod:`smartmocap.train.loop`: run directory, ``log.csv``,
``loss.png``, ``last.pt`` / ``best.pt`` (best validation error: MPJPE in cm for the motion
prior, mean geodesic error in degrees for the pose prior) / ``weights.pt``, resume, NaN/inf stop,
DDP under ``torchrun``); what differs between the priors (model, batch loss, validation metrics
and their names, data) is a task object of :mod:`smartmocap.priors.tasks` chosen by ``prior``.
The config is :class:`~smartmocap.priors.train_config.TrainConfig` (``configs/prior/*.yaml``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import Tensor
from torch.utils.data import Dataset

from smartmocap.body.model import load_body_model
from smartmocap.data.clips import find_clips, oversample
from smartmocap.data.windows import assign_splits
from smartmocap.errors import InputError
from smartmocap.priors.tasks import TASKS, make_task
from smartmocap.priors.train_config import TrainConfig
from smartmocap.train.checkpoint import Checkpointable
from smartmocap.train.loop import start_run, train_loop
from smartmocap.train.task import TrainTask

__all__ = ["build_datasets", "build_model", "train_prior"]


def build_datasets(cfg: TrainConfig) -> tuple[Dataset, Dataset | None, tuple[Tensor, Tensor] | None, Tensor | None]:
    """Datasets of ``cfg.data`` -> ``(train, val | None, feature stats | None, rest joints (22, 3))``.

    The split is by file (``assign_splits``: ``val_pool``, ``test_clips``); the task of
    ``cfg.prior`` makes the datasets and the stats (the motion prior's come from the training set).
    """
    paths = find_clips(cfg.data)
    split = assign_splits(paths, cfg.val_fraction, cfg.split_seed, cfg.val_pool, cfg.test_clips)
    train_paths, val_paths = split["train"], split["val"]
    if not train_paths:
        raise InputError(", ".join(cfg.data), "no training clips left after the validation and test splits "
                         "(config fields val_fraction, val_pool, test_clips)")
    train_paths = oversample(train_paths, cfg.oversample)
    body_model = load_body_model(cfg.body_model)
    rest = body_model.rest_joints(torch.zeros(1, 10))[0, :22].float()
    task = TASKS[cfg.prior]
    train, val = task.datasets(cfg, train_paths, val_paths, body_model)
    return train, val, task.data_stats(train), rest


def build_model(cfg: TrainConfig) -> Checkpointable:
    """An untrained prior of the configured kind and size."""
    return make_task(cfg).build_model()


def train_prior(cfg: TrainConfig, resume: str | Path | None = None, overwrite: bool = False,
                datasets: tuple[Dataset, Dataset | None] | None = None,
                stats: tuple[Tensor, Tensor] | None = None, rest_joints: Tensor | None = None) -> Path:
    """Train the prior of ``cfg.prior``; returns the run directory.

    ``datasets`` (train, val) replace ``cfg.data`` (tests, custom data); then ``stats`` (motion
    feature mean/std, 198 values each; computed from the training set when None and not resuming)
    and ``rest_joints (22, 3)`` (pose prior joint term; off when None) come with them.
    ``resume``: a ``last.pt`` to continue from (its model, optimizer, stats, epoch and step).
    """
    cfg.validate()
    task_cls = TASKS[cfg.prior]
    run = start_run(cfg, task_cls, resume, overwrite)

    # data (all input checks happen here, before any training work)
    if datasets is None:
        train_set, val_set, data_stats, rest_joints = build_datasets(cfg)
        stats = stats if stats is not None else data_stats
    else:
        train_set, val_set = datasets
        if stats is None and run.ckpt is None:
            stats = task_cls.data_stats(train_set)
    task: TrainTask[Any] = make_task(cfg, stats=stats, rest_joints=rest_joints)
    return train_loop(run, task, train_set, val_set, data_source=", ".join(cfg.data) or None)
