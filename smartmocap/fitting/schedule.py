"""The fit's schedule: the motion prior's frame grid, the chunk layout and the stages a fit runs.

The motion prior was trained at :data:`PRIOR_FPS`; an input at another rate is seen by it on a
30 fps grid (:func:`prior_frame_step` input frames per prior frame). Chunks span
``chunk_length`` frames of that grid, so more input frames at 60 fps (:func:`plan`). After the
batched chunk stage, ``stitch_len`` neighbouring problems at a time are stitched
(:func:`smartmocap.fitting.chunks.group_starts`), level after level, until one sequence is
left; then the final stage. :func:`plan` is what the fitter runs; :func:`stage_names` is its list
of stage names (for progress displays).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from smartmocap.fitting import chunks as ch
from smartmocap.fitting.config import FitConfig

PRIOR_FPS = 30.0
"""The frame rate the motion prior was trained at."""


def prior_frame_step(fps: float, tolerance: float = 0.05) -> float:
    """Input frames per motion-prior frame; exactly 1 within ``tolerance`` of 30 fps."""
    step = float(fps) / PRIOR_FPS
    return 1.0 if abs(step - 1.0) <= tolerance else step


def prior_rows(num_frames: int, frame_step: float) -> torch.Tensor | None:
    """Fractional frame-axis positions ``(n,)`` of the motion prior's 30 fps grid from frame 0, or
    None when the input already is at 30 fps (``frame_step == 1``)."""
    if frame_step == 1.0:
        return None
    n = int(math.floor((num_frames - 1) / frame_step + 1e-9)) + 1  # the last input frame included when on the grid
    return torch.arange(n, dtype=torch.float64) * frame_step


@dataclass(frozen=True)
class FitPlan:
    """The stages of one fit: the chunk layout and the groups stitched at each level."""

    chunk_starts: list[int]
    """First frame of each chunk of stage 2 (``[0]``: the whole sequence is one chunk)."""
    chunk_length: int
    """Input frames per chunk."""
    stitch_levels: list[list[list[int]]]
    """Per stitching level, the groups of problem indices (of the level before) merged into one."""

    @property
    def names(self) -> list[str]:
        """Stage names in order: ``init``, ``chunks``, ``stitch1`` .. ``stitchN``, ``final``; a
        stage's index in this list is the ``<k>`` of its ``stages/<k>_<name>.npz``."""
        return ["init", "chunks", *(f"stitch{k}" for k in range(1, len(self.stitch_levels) + 1)), "final"]


def plan(cfg: FitConfig, num_frames: int, frame_step: float) -> FitPlan:
    """The schedule of a fit of ``num_frames`` input frames (``frame_step`` input frames per prior frame)."""
    T = num_frames
    L = min(int(round(cfg.chunk_length * frame_step)), T)
    overlap = int(round(cfg.chunk_overlap * frame_step))
    starts = ch.chunk_starts(T, L, min(overlap, L - 1)) if T > L else [0]
    levels = []
    n = len(starts)
    while n > 1:
        groups = ch.group_starts(n, cfg.stitch_len)
        levels.append(groups)
        n = len(groups)
    return FitPlan(starts, L, levels)


def stage_names(cfg: FitConfig, num_frames: int, fps: float) -> list[str]:
    """The stages a fit of ``num_frames`` frames at ``fps`` runs, in order, e.g.
    ``["init", "chunks", "stitch1", "stitch2", "final"]`` (:attr:`FitPlan.names`)."""
    return plan(cfg, num_frames, prior_frame_step(fps)).names
