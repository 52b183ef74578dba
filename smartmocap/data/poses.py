"""Training items of the pose prior: individual frames' body poses of processed clips.

The pose prior's counterpart of :mod:`smartmocap.data.windows` (the motion prior's windows).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from smartmocap.data.amass import read_amass


class PoseFrameDataset(Dataset):
    """Individual frames' body poses. Items ``{"body_pose": (21, 3) float32, "clip": int}``."""

    def __init__(self, body_poses: Sequence[np.ndarray | Tensor], stride: int = 1):
        """``body_poses``: per clip ``(N_i, 21, 3)`` or ``(N_i, 63)`` axis-angle."""
        chunks, clip_ids = [], []
        for i, bp in enumerate(body_poses):
            bp = torch.as_tensor(np.asarray(bp, dtype=np.float32)).reshape(-1, 21, 3)[::stride]  # (N_i / stride, 21, 3)
            chunks.append(bp)
            clip_ids.append(torch.full((bp.shape[0],), i, dtype=torch.int64))
        self.body_pose = torch.cat(chunks) if chunks else torch.zeros(0, 21, 3)
        self.clip = torch.cat(clip_ids) if clip_ids else torch.zeros(0, dtype=torch.int64)

    @classmethod
    def from_clips(cls, paths: Sequence[str | Path], stride: int = 1) -> PoseFrameDataset:
        """Body poses (``poses[:, 3:66]``) of AMASS-layout ``.npz`` clips
        (:func:`smartmocap.data.amass.read_amass`)."""
        cache: dict[Path, np.ndarray] = {}  # a clip listed again (oversampling) is read once
        for p in map(Path, paths):
            if p not in cache:
                cache[p] = read_amass(p).poses[:, 3:66]
        return cls([cache[Path(p)] for p in paths], stride)

    def __len__(self) -> int:
        return int(self.body_pose.shape[0])

    def __getitem__(self, i: int) -> dict[str, Tensor | int]:
        return {"body_pose": self.body_pose[i], "clip": int(self.clip[i])}
