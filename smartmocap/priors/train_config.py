"""The configuration of a prior training (``configs/prior/*.yaml``): :class:`TrainConfig`.

Its keys are the YAML keys of the configs and the ``config`` stored in the checkpoints; the
loop's own fields among them (epochs, batch size, learning rate schedule, device, ...) are
inherited from :class:`smartmocap.train.loop.LoopConfig`, so the config is the loop's config.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from smartmocap import config
from smartmocap.errors import InputError
from smartmocap.train.loop import LoopConfig

PRIORS: tuple[str, ...] = ("motion", "pose")
"""The values of ``TrainConfig.prior`` (``smartmocap.priors.tasks.TASKS`` has a task for each)."""


@dataclass
class TrainConfig(LoopConfig):
    """Everything a prior training run needs; ``configs/prior/*.yaml`` set these keys.

    The loop's fields (:class:`~smartmocap.train.loop.LoopConfig`: ``out``, ``epochs``, ``lr``,
    ..., ``progress``) come first, with the loop's defaults except ``out``; the paper's values
    are these defaults: ``batch_size`` 30, ``lr`` 3e-5, ``lr_schedule`` ``"constant"``,
    ``val_every`` 10."""

    out: str = "runs/prior"  # a loop field (documented there) with this config's default
    prior: Literal["motion", "pose"] = "motion"
    """Which prior: ``"motion"`` (motion VAE over 25-frame windows) or ``"pose"`` (VPoser-style)."""
    data: list[str] = field(default_factory=list)
    """Folder(s) of processed AMASS-layout clips (``*.npz``, searched recursively); one folder
    may be given as a string."""
    body_model: str = "standin"
    """Body model for joint positions (``"standin"`` or a SMPL/SMPL+H file); mean shape is used."""
    width: int = 1024
    """Motion VAE channel width D (paper: 1024)."""
    latent: int = 1024
    """Motion VAE latent size L (paper: 1024)."""
    pose_hidden: int = 512
    """Pose VAE hidden width (VPoser v2: 512)."""
    pose_latent: int = 32
    """Pose VAE latent size (VPoser: 32)."""
    window: int = 25
    """Motion window length in frames (paper: 25 at 30 fps)."""
    val_fraction: float = 0.2
    """Fraction of clips (whole files) held out for validation (paper: 20 %)."""
    split_seed: int = 0
    """Seed of the train/validation split of the clips."""
    val_pool: list[str] = field(default_factory=lambda: ["*"])
    """Glob patterns (clip file stems) of the clips the validation split is drawn from
    (``val_fraction`` of them); clips outside the pool all train (data/windows.py ``assign_splits``)."""
    oversample: dict[str, int] = field(default_factory=dict)
    """Training clips whose stem matches a pattern are used this many times per epoch (e.g.
    ``{"dataset-1_*": 6}``: the 138 dataset-1 clips weigh as ~830 among dataset-2's 2700)."""
    test_clips: list[str] = field(default_factory=list)
    """Glob patterns (clip file stems) of a test split: never trained or validated on
    (e.g. ``dataset-2_*_00[123]``, the Bandai-Namco dataset-2 test takes)."""
    windows_per_clip: int = 1
    """Random windows drawn per training clip per epoch (paper: 1; small data sets need more)."""
    val_windows_per_clip: int = 8
    """Fixed windows per validation clip."""
    pose_frame_stride: int = 1
    """Pose prior: use every k-th frame of each clip."""
    mirror: bool = False
    """Augment: mirror each training item left-right with probability 0.5 (priors/augment.py)."""
    dropout: float = 0.0
    """Motion prior: dropout on the encoder's flattened output and the decoder's first layer
    (paper: 0; parameter-free, the checkpoint layout is unchanged)."""
    refloor: bool = True
    """Motion prior: put the mean-shape body's floor at z = 0 in every training window
    (``MotionWindowDataset(refloor=...)``); weights trained before this existed used False."""
    speed_range: list[float] | None = None
    """Augment (motion prior): play each training window at a random speed in ``[lo, hi]``
    (log-uniform; data/windows.py); ``None`` keeps the clips' own speed."""
    rec_weight: float = 5.0
    """Motion VAE: weight of the reconstruction MSE (paper: 5)."""
    kl_max: float = 1.0
    """Motion VAE: KL weight at the top of each annealing cycle (paper: 1)."""
    kl_cycle_epochs: float = 20.0
    """Motion VAE: length of the cyclic KL annealing cycle in epochs (paper: 20; 0: constant)."""
    kl_ramp_epochs: float = 10.0
    """Motion VAE: epochs of the linear 0 -> kl_max ramp at the start of each cycle (paper: 10)."""
    pose_w_rot: float = 0.5
    """Pose VAE: weight of the rotation-matrix reconstruction term (see priors/losses.py)."""
    pose_w_jpos: float = 10.0
    """Pose VAE: weight of the joint-position reconstruction term (m^2)."""
    pose_w_kl: float = 0.005
    """Pose VAE: weight of the KL term (VPoser v2: 0.005)."""

    def validate(self, source: str | Path | None = None) -> None:
        """Raise :class:`InputError` on impossible values (naming the config field)."""
        def bad(msg: str) -> None:
            raise InputError(source, msg)

        if self.prior not in PRIORS:
            bad(f"prior must be one of {', '.join(map(repr, PRIORS))}, got {self.prior!r}")
        if self.lr_schedule not in ("constant", "cosine"):
            bad(f"lr_schedule must be 'constant' or 'cosine', got {self.lr_schedule!r}")
        if self.export_dtype not in ("float32", "float16"):
            bad(f"export_dtype must be 'float32' or 'float16', got {self.export_dtype!r}")
        if not 0.0 <= self.dropout < 1.0:
            bad(f"dropout must be in [0, 1), got {self.dropout}")
        for name in ("width", "latent", "pose_hidden", "pose_latent", "window", "windows_per_clip",
                     "val_windows_per_clip", "pose_frame_stride", "epochs", "batch_size", "val_every", "log_every"):
            if getattr(self, name) < 1:
                bad(f"{name} must be >= 1, got {getattr(self, name)}")
        bad_factors = {k: v for k, v in self.oversample.items() if int(v) < 1}
        if bad_factors:
            bad(f"oversample factors must be >= 1, got {bad_factors}")
        if not 0.0 <= self.val_fraction < 1.0:
            bad(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            bad(f"lr must be positive, got {self.lr}")
        sr = self.speed_range
        if sr is not None and not (len(sr) == 2 and 0 < sr[0] <= sr[1] and math.isfinite(sr[1])):
            bad(f"speed_range must be null or [lo, hi] with 0 < lo <= hi, got {list(sr)}")
        if not (self.device == "cpu" or self.device.startswith("cuda")):
            bad(f"device must be 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")


def load_config(path: str | Path | None, overrides: dict[str, Any] | None = None,
                sets: Sequence[str] = ()) -> TrainConfig:
    """Read a YAML config (keys of :class:`TrainConfig`), apply ``overrides`` (None values
    are ignored), then ``sets`` (``"key=value"`` strings), and validate. Unknown keys and wrong
    types raise :class:`InputError` (:mod:`smartmocap.config`)."""
    cfg = config.load(TrainConfig, path, overrides=overrides, sets=sets)
    cfg.validate(path)
    return cfg


def config_from_dict(raw: dict[str, Any], source: str | Path | None = None) -> TrainConfig:
    """A validated :class:`TrainConfig` from a dict (e.g. a checkpoint's ``config``); keys
    starting with ``_`` (a run's metadata) are skipped."""
    cfg = config.from_dict(TrainConfig, raw, source)
    cfg.validate(source)
    return cfg
