"""Learned priors: the SmartMocap motion VAE and the VPoser-style pose VAE.

``load_default_motion_prior()`` / ``load_default_pose_prior()`` return the shipped weights
(``smartmocap/assets/motion_prior_cpu.pt``, ``pose_prior.pt``; trained on the Bandai-Namco clips
retargeted to the stand-in body, CC BY-NC 4.0 data) in eval mode. Train others with
``smartmocap train-prior`` and load them with ``MotionVAE.load(path)`` / ``PoseVAE.load(path)``.
"""

from __future__ import annotations

from pathlib import Path

import torch

from smartmocap.errors import InputError
from smartmocap.priors.motion_vae import MotionVAE, MotionVAEConfig
from smartmocap.priors.pose_vae import PoseDecoded, PoseVAE, PoseVAEConfig

ASSETS = Path(__file__).resolve().parent.parent / "assets"
DEFAULT_MOTION_PRIOR = ASSETS / "motion_prior_cpu.pt"
DEFAULT_POSE_PRIOR = ASSETS / "pose_prior.pt"

__all__ = ["MotionVAE", "MotionVAEConfig", "PoseVAE", "PoseVAEConfig", "PoseDecoded",
           "load_default_motion_prior", "load_default_pose_prior",
           "DEFAULT_MOTION_PRIOR", "DEFAULT_POSE_PRIOR"]


def _missing(path: Path, what: str) -> InputError:
    return InputError(path, f"shipped {what} weights not found; train them (smartmocap.priors.train.train_prior "
                      "with a config from configs/prior/, the train-prior command) and put the run's "
                      f"weights.pt here")


def load_default_motion_prior(map_location: str | torch.device = "cpu") -> MotionVAE:
    """The shipped motion prior (small CPU configuration), eval mode, float32."""
    if not DEFAULT_MOTION_PRIOR.is_file():
        raise _missing(DEFAULT_MOTION_PRIOR, "motion prior")
    return MotionVAE.load(DEFAULT_MOTION_PRIOR, map_location)


def load_default_pose_prior(map_location: str | torch.device = "cpu") -> PoseVAE:
    """The shipped pose prior, eval mode, float32."""
    if not DEFAULT_POSE_PRIOR.is_file():
        raise _missing(DEFAULT_POSE_PRIOR, "pose prior")
    return PoseVAE.load(DEFAULT_POSE_PRIOR, map_location)
