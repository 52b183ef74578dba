"""What differs between the priors' trainings: one small task object per prior kind.

The tasks implement the training loop's interface (:class:`smartmocap.train.task.TrainTask`,
:mod:`smartmocap.train.loop`); besides it, ``datasets(cfg, train_paths, val_paths, body_model)``
and ``data_stats(train)`` make the data of the kind (class/static methods: they run before the
task exists).

``TASKS`` maps ``TrainConfig.prior`` to the task class; :func:`make_task` builds one.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import torch
from torch import Tensor, nn
from torch.utils.data import Dataset

from smartmocap.data.poses import PoseFrameDataset
from smartmocap.data.windows import MotionWindowDataset, feature_stats
from smartmocap.geometry.rotations import axis_angle_to_matrix
from smartmocap.priors import augment, losses
from smartmocap.priors.motion_vae import MotionVAE, MotionVAEConfig
from smartmocap.priors.pose_vae import PoseVAE, PoseVAEConfig
from smartmocap.priors.train_config import TrainConfig
from smartmocap.train.checkpoint import Checkpointable


class MotionTask:
    """The motion VAE over windows ``x (B, 25, 22, 9)``: ``5 * MSE + w_kl * KL`` with cyclic KL
    annealing; validation MPJPE (cm), orientation error (deg) and normalized MSE of the
    encoder mean's reconstruction. ``stats``: feature mean/std (198 each) set on a new model."""

    model_class: ClassVar[type[Checkpointable]] = MotionVAE
    description: ClassVar[str] = "motion prior"
    terms: ClassVar[tuple[str, ...]] = ("rec", "kl")
    metric_names: ClassVar[tuple[str, ...]] = ("val_mpjpe_cm", "val_rot_deg", "val_rec")

    def __init__(self, cfg: TrainConfig, stats: tuple[Tensor, Tensor] | None = None):
        self.cfg, self.stats = cfg, stats

    def to(self, device: torch.device) -> MotionTask:
        """Nothing to move (the stats travel with the model)."""
        return self

    def build_model(self) -> MotionVAE:
        cfg = self.cfg
        model = MotionVAE(MotionVAEConfig(width=cfg.width, latent=cfg.latent, frames=cfg.window, dropout=cfg.dropout))
        if self.stats is not None:
            model.set_stats(*self.stats)
        return model

    def kl_weight(self, epoch: float) -> float:
        return losses.kl_weight(epoch, self.cfg.kl_cycle_epochs, self.cfg.kl_ramp_epochs, self.cfg.kl_max)

    def loss(self, model: nn.Module, batch: dict[str, Any], device: torch.device, generator: torch.Generator,
             w_kl: float) -> tuple[Tensor, dict[str, Tensor]]:
        x = batch["x"].to(device, torch.float32, non_blocking=True)  # (B, T, 22, 9)
        if self.cfg.mirror:
            x = augment.random_mirror(x, generator, augment.mirror_features)
        xn_rec, xn, mu, logvar = model(x, generator)
        loss, rec, kl = losses.motion_vae_loss(xn_rec, xn, mu, logvar, w_kl, self.cfg.rec_weight)
        return loss, {"rec": rec, "kl": kl}

    def eval_sums(self, model: MotionVAE, batch: dict[str, Any], device: torch.device) -> Tensor:
        x = batch["x"].to(device, torch.float32)  # (B, T, 22, 9)
        xn = model.normalize(x)  # (B, T, 198)
        mu, _ = model.encode_normalized(xn)
        xn_rec = model.decode_normalized(mu)
        pos_cm, rot_deg = losses.motion_errors(model.denormalize(xn_rec), x)  # (B, T, 22) each
        rec = ((xn_rec - xn) ** 2).mean((-1, -2))  # (B,)
        n = torch.tensor(float(x.shape[0]), device=device)
        return torch.stack([pos_cm.mean((-1, -2)).sum(), rot_deg.mean((-1, -2)).sum(), rec.sum(), n]).double()

    @classmethod
    def datasets(cls, cfg: TrainConfig, train_paths: Sequence[Path], val_paths: Sequence[Path],
                 body_model: Any) -> tuple[Dataset, Dataset | None]:
        """Random windows of the training clips (re-drawn every epoch), fixed ones of the
        validation clips (data/windows.py)."""
        train = MotionWindowDataset(train_paths, body_model, window=cfg.window, windows_per_clip=cfg.windows_per_clip,
                                    generator=torch.Generator().manual_seed(cfg.seed),
                                    speed_range=None if cfg.speed_range is None else tuple(cfg.speed_range),
                                    refloor=cfg.refloor)
        val = None
        if val_paths:
            val = MotionWindowDataset(val_paths, body_model, window=cfg.window,
                                      windows_per_clip=cfg.val_windows_per_clip,
                                      generator=torch.Generator().manual_seed(cfg.seed + 7919), refloor=cfg.refloor)
        return train, val

    @staticmethod
    def data_stats(train: Dataset) -> tuple[Tensor, Tensor]:
        """Feature mean and std (198 each) of the training windows."""
        mean, std = feature_stats(train)
        return torch.as_tensor(mean), torch.as_tensor(std)


class PoseTask:
    """The VPoser-style pose VAE over ``body_pose (B, 21, 3)``: rotation-matrix, joint-position
    and KL terms (priors/losses.py); validation geodesic error (deg) and MPJPE (cm, NaN without
    ``rest_joints (22, 3)``, which also switch the joint term off)."""

    model_class: ClassVar[type[Checkpointable]] = PoseVAE
    description: ClassVar[str] = "pose prior"
    terms: ClassVar[tuple[str, ...]] = ("rot", "jpos", "kl")
    metric_names: ClassVar[tuple[str, ...]] = ("val_rot_deg", "val_mpjpe_cm")

    def __init__(self, cfg: TrainConfig, rest_joints: Tensor | None = None):
        self.cfg, self.rest = cfg, rest_joints
        self.weights = losses.PoseLossWeights(cfg.pose_w_rot, cfg.pose_w_jpos, cfg.pose_w_kl)

    def to(self, device: torch.device) -> PoseTask:
        """Move the rest joints to ``device``."""
        if self.rest is not None:
            self.rest = self.rest.to(device)
        return self

    def build_model(self) -> PoseVAE:
        return PoseVAE(PoseVAEConfig(hidden=self.cfg.pose_hidden, latent=self.cfg.pose_latent))

    def kl_weight(self, epoch: float) -> float:
        return self.cfg.pose_w_kl  # constant; the loss weights it (PoseLossWeights.w_kl)

    def loss(self, model: nn.Module, batch: dict[str, Any], device: torch.device, generator: torch.Generator,
             w_kl: float) -> tuple[Tensor, dict[str, Tensor]]:
        bp = batch["body_pose"].to(device, torch.float32, non_blocking=True)  # (B, 21, 3)
        if self.cfg.mirror:
            bp = augment.random_mirror(bp, generator, augment.mirror_body_pose)
        R_rec, mu, scale = model(bp, generator)
        return losses.pose_vae_loss(R_rec, axis_angle_to_matrix(bp), mu, scale, self.weights, self.rest)

    def eval_sums(self, model: PoseVAE, batch: dict[str, Any], device: torch.device) -> Tensor:
        bp = batch["body_pose"].to(device, torch.float32)  # (B, 21, 3)
        R_rec = model.decode_matrot(model.encode(bp).loc)  # (B, 21, 3, 3)
        rot_deg = losses.pose_errors_deg(R_rec, bp).mean(-1)  # (B,)
        if self.rest is not None:
            j_rec = losses.pose_joints(R_rec, self.rest)
            j_true = losses.pose_joints(axis_angle_to_matrix(bp), self.rest)
            pos_cm = ((j_rec - j_true).norm(dim=-1) * 100.0).mean(-1)  # (B,)
        else:
            pos_cm = torch.full_like(rot_deg, float("nan"))
        n = torch.tensor(float(bp.shape[0]), device=device)
        return torch.stack([rot_deg.sum(), pos_cm.sum(), n]).double()

    @classmethod
    def datasets(cls, cfg: TrainConfig, train_paths: Sequence[Path], val_paths: Sequence[Path],
                 body_model: Any) -> tuple[Dataset, Dataset | None]:
        """Every ``pose_frame_stride``-th frame of the clips (data/poses.py)."""
        train = PoseFrameDataset.from_clips(train_paths, cfg.pose_frame_stride)
        val = PoseFrameDataset.from_clips(val_paths, cfg.pose_frame_stride) if val_paths else None
        return train, val

    @staticmethod
    def data_stats(train: Dataset) -> None:
        """None: the pose VAE normalizes its input with its first BatchNorm."""
        return None


TASKS: dict[str, type[MotionTask] | type[PoseTask]] = {"motion": MotionTask, "pose": PoseTask}
"""``TrainConfig.prior`` (one of ``train_config.PRIORS``) -> task class."""


def make_task(cfg: TrainConfig, stats: tuple[Tensor, Tensor] | None = None,
              rest_joints: Tensor | None = None) -> MotionTask | PoseTask:
    """The task of ``cfg.prior``: the motion task takes ``stats``, the pose task ``rest_joints``."""
    if cfg.prior == "motion":
        return MotionTask(cfg, stats)
    if cfg.prior == "pose":
        return PoseTask(cfg, rest_joints)
    raise ValueError(f"unknown prior {cfg.prior!r}; known: {', '.join(TASKS)}")
