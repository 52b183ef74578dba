"""Training of the keypoint-to-body regressor (``smartmocap train-regressor``).

The data split is the priors' (:func:`smartmocap.data.windows.assign_splits`: the same
``val_pool``, ``test_clips``, ``val_fraction`` and ``split_seed`` give the same clips), the views
are generated on the fly (``synthesis.py``) and the loop is the shared one
(:mod:`smartmocap.train.loop` with :class:`~smartmocap.regressor.task.RegressorTask`):
resume from ``last.pt``, ``log.csv``, ``loss.png``, NaN/inf stop with the batch saved, DDP under
``torchrun``, ``weights.pt`` exported from ``best.pt`` (lowest ``val_score``). The trained model
loads with :func:`smartmocap.regressor.model.load_regressor` (or ``BodyRegressor.load``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import torch
from torch.utils.data import Dataset

from smartmocap import config
from smartmocap.body.model import load_body_model
from smartmocap.data.clips import find_clips, oversample
from smartmocap.data.windows import assign_splits
from smartmocap.errors import InputError
from smartmocap.regressor.model import RegressorNetConfig
from smartmocap.regressor.synthesis import ViewSamplerConfig
from smartmocap.regressor.task import LossWeights, RegressorTask
from smartmocap.train.loop import LoopConfig, start_run, train_loop

__all__ = ["RegressorTrainConfig", "build_task_and_data", "load_config", "train_regressor"]


@dataclass
class RegressorTrainConfig(LoopConfig):
    """Everything a regressor training run needs; ``configs/regressor/*.yaml`` set these keys.

    The loop's fields (:class:`~smartmocap.train.loop.LoopConfig`: ``out``, ``epochs``, ``lr``,
    ..., ``progress``) come first; those redeclared here take the regressor's defaults. The views
    are rendered on the CPU in the main process whatever the ``device`` (the ``num_workers``
    DataLoader workers only slice windows); ``seed`` also draws the window starts and views."""

    # loop fields (documented there) with the regressor's defaults
    out: str = "runs/regressor"
    epochs: int = 20
    batch_size: int = 64
    lr: float = 1e-3
    min_lr: float = 2e-5
    lr_schedule: Literal["constant", "cosine"] = "cosine"
    warmup_steps: int = 200
    grad_clip: float = 1.0
    val_every: int = 2
    export_dtype: Literal["float32", "float16"] = "float16"

    data: list[str] = field(default_factory=list)
    """Folder(s) of processed AMASS-layout clips (``*.npz``, searched recursively)."""
    body_model: str = "standin"
    """Body model the views are made with and the loss poses (``"standin"`` or a SMPL file)."""
    net: RegressorNetConfig = field(default_factory=RegressorNetConfig)
    """Network size."""
    views: ViewSamplerConfig = field(default_factory=ViewSamplerConfig)
    """Random cameras and detections of the training views."""
    loss: LossWeights = field(default_factory=LossWeights)
    """Loss weights."""
    window: int = 64
    """Frames per training window (30 fps)."""
    fps: float = 30.0
    """Frame rate of the clips (moving cameras' speeds use it)."""
    val_fraction: float = 0.2
    """As the priors': fraction of the validation pool held out."""
    split_seed: int = 0
    """As the priors': seed of the split."""
    val_pool: list[str] = field(default_factory=lambda: ["*"])
    """As the priors': clip stems the validation split is drawn from."""
    test_clips: list[str] = field(default_factory=list)
    """As the priors': clip stems never trained or validated on."""
    oversample: dict[str, int] = field(default_factory=dict)
    """As the priors': training clips matching a pattern are used this many times per epoch."""
    windows_per_clip: int = 4
    """Random windows per training clip and epoch."""
    val_windows_per_clip: int = 2
    """Fixed windows (each with one fixed random view) per validation clip."""

    def validate(self, source: str | Path | None = None) -> None:
        """Raise :class:`InputError` on impossible values (naming the config field)."""
        def bad(msg: str) -> None:
            raise InputError(source, msg)

        for name in ("window", "windows_per_clip", "val_windows_per_clip", "epochs", "batch_size", "val_every",
                     "log_every"):
            if getattr(self, name) < 1:
                bad(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("width", "blocks", "kernel"):
            if getattr(self.net, name) < 1:
                bad(f"net.{name} must be >= 1, got {getattr(self.net, name)}")
        if self.net.kernel % 2 != 1:
            bad(f"net.kernel must be odd, got {self.net.kernel}")
        if not 0.0 <= self.net.dropout < 1.0:
            bad(f"net.dropout must be in [0, 1), got {self.net.dropout}")
        try:
            self.views.validate()
        except ValueError as e:
            bad(str(e))
        if any(getattr(self.loss, k) < 0 for k in vars(self.loss)):
            bad("loss weights must be >= 0")
        if not 0.0 <= self.val_fraction < 1.0:
            bad(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            bad(f"lr must be positive, got {self.lr}")
        if self.lr_schedule not in ("constant", "cosine"):
            bad(f"lr_schedule must be 'constant' or 'cosine', got {self.lr_schedule!r}")
        if self.export_dtype not in ("float32", "float16"):
            bad(f"export_dtype must be 'float32' or 'float16', got {self.export_dtype!r}")
        if not (self.device == "cpu" or self.device.startswith("cuda")):
            bad(f"device must be 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")
        if any(int(v) < 1 for v in self.oversample.values()):
            bad(f"oversample factors must be >= 1, got {self.oversample}")


def load_config(path: str | Path | None, sets: Sequence[str] = ()) -> RegressorTrainConfig:
    """Read a YAML config, apply ``sets`` (``"key=value"``), validate."""
    cfg = config.load(RegressorTrainConfig, path, sets=sets)
    cfg.validate(path)
    return cfg


def build_task_and_data(cfg: RegressorTrainConfig) -> tuple[RegressorTask, Dataset, Dataset | None]:
    """The task and its (train, val) data sets from ``cfg.data`` (every input check happens here)."""
    paths = find_clips(cfg.data)
    split = assign_splits(paths, cfg.val_fraction, cfg.split_seed, cfg.val_pool, cfg.test_clips)
    if not split["train"]:
        raise InputError(", ".join(cfg.data), "no training clips left after the validation and test splits")
    body_model = load_body_model(cfg.body_model)
    train, val = RegressorTask.datasets(oversample(split["train"], cfg.oversample), split["val"], cfg.window,
                                        cfg.windows_per_clip, cfg.val_windows_per_clip, cfg.views, body_model, cfg.seed)
    return RegressorTask(cfg.net, cfg.views, cfg.loss, body_model, cfg.fps), train, val


def train_regressor(cfg: RegressorTrainConfig, resume: str | Path | None = None, overwrite: bool = False,
                    task_and_data: tuple[RegressorTask, Dataset, Dataset | None] | None = None) -> Path:
    """Train the regressor; returns the run directory (module docstring).
    ``task_and_data`` replaces ``cfg.data`` (tests, custom data)."""
    cfg.validate()
    if cfg.num_threads > 0:
        torch.set_num_threads(cfg.num_threads)
    task, train, val = task_and_data if task_and_data is not None else build_task_and_data(cfg)
    run = start_run(cfg, RegressorTask, resume, overwrite)
    return train_loop(run, task, train, val, data_source=", ".join(cfg.data) or None)
