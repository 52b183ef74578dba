"""Training windows of the priors: random 25-frame windows of processed clips.

Each clip (AMASS layout, :func:`smartmocap.data.amass.read_amass`) is posed once with the mean
shape (betas = 0, as the paper computes its joint positions) to world joints and global joint
orientations; an item is a random window, canonicalized at its first frame
(:func:`smartmocap.geometry.canonical.canonicalize_motion`: root ground projection at the origin,
forward on +Y), as the motion features ``x (T, 22, 9)`` (:func:`smartmocap.body.motion.motion_features`)
plus the window's body pose for the pose prior.

Speed augmentation (``speed_range=(lo, hi)``): each item plays its clip at a random speed
``s`` drawn log-uniformly from ``[lo, hi]``: frame ``k`` of the window is the clip at time
``start + s * k`` (positions interpolated linearly, rotations by quaternion slerp), as if the
person moved ``s`` times faster. Positions scale linearly with speed, which a small data set
covers only at a few speeds.

Randomness: window starts (and speeds) of epoch ``e`` come from a seed drawn once from
``generator`` plus ``e`` (:meth:`MotionWindowDataset.set_epoch`), so items are the same in every
DataLoader worker.
"""

from __future__ import annotations

import fnmatch
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from smartmocap.body.motion import flatten_features, motion_features
from smartmocap.body.skeleton import NUM_BODY_JOINTS
from smartmocap.data.amass import TOE_JOINTS, clip_tensors, estimate_floor, read_amass, sole_offset
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot
from smartmocap.geometry.canonical import canonicalize_motion


def mean_shape_floor(joints_w: Tensor, fps: float, sole: float) -> float:
    """Floor height (m) of a mean-shape motion: ``joints_w (T, 22, 3)`` world joints (Z up) ->
    the z at which the mesh sole of a resting foot is (:func:`smartmocap.data.amass.estimate_floor`
    on the toe joints, ``sole`` = :func:`smartmocap.data.amass.sole_offset` of the mean shape)."""
    toes = joints_w[:, list(TOE_JOINTS)].detach().double().cpu().numpy()
    floor_z, _ = estimate_floor(toes, fps, sole)
    return float(floor_z)


def _warn(msg: str) -> None:
    print(f"warning: {msg}", file=sys.stderr)


class MotionWindowDataset(Dataset):
    """Random canonical windows of processed clips.

    ``clip_paths``: processed ``.npz`` clips; ``body_model``: a BodyModel (joints with betas = 0);
    ``window``: frames per item; ``windows_per_clip``: items per clip and epoch; ``generator``:
    seeds the window starts (default seed 0). Corrupt clips and clips shorter than ``window`` are
    skipped with a warning, or raise :class:`InputError` when only one clip is given.

    ``refloor`` (default True): the clips' floor was put at z = 0 at import with each clip's own
    shape, but the windows pose the MEAN shape, whose feet sit elsewhere (2-4 cm below the floor
    on the Bandai clips). So the floor is estimated again on the mean-shape body
    (:func:`mean_shape_floor`, the same rule as at import) and subtracted: the mean-shape sole
    touches z = 0, as the fitter's ground term expects.

    Items: ``{"x": (window, 22, 9) float32, "body_pose": (window, 21, 3) float32 axis-angle,
    "clip": int}`` (``clip`` indexes :attr:`paths`).
    """

    def __init__(self, clip_paths: Sequence[str | Path], body_model: Any, window: int = 25,
                 windows_per_clip: int = 1, generator: torch.Generator | None = None,
                 speed_range: tuple[float, float] | None = None, refloor: bool = True):
        if window < 1 or windows_per_clip < 1:
            raise ValueError("window and windows_per_clip must be >= 1")
        if speed_range is not None and not 0 < speed_range[0] <= speed_range[1]:
            raise ValueError(f"speed_range must be 0 < lo <= hi (got {speed_range})")
        self.speed_range = None if speed_range is None else (float(speed_range[0]), float(speed_range[1]))
        self.window = int(window)
        self.windows_per_clip = int(windows_per_clip)
        single = len(clip_paths) == 1
        self.paths: list[Path] = []
        self.joints_w: list[Tensor] = []  # (T, 22, 3) float32
        self.R_global_w: list[Tensor] = []  # (T, 22, 3, 3)
        self.body_pose: list[Tensor] = []  # (T, 21, 3)
        dtype = body_model.v_template.dtype
        sole = sole_offset(body_model) if refloor else 0.0
        self.refloor = bool(refloor)
        loaded: dict[Path, int] = {}  # a clip listed again (oversampling) shares the first copy's tensors
        for p in clip_paths:
            p = Path(p)
            if p in loaded:
                k = loaded[p]
                self.paths.append(p)
                self.joints_w.append(self.joints_w[k])
                self.R_global_w.append(self.R_global_w[k])
                self.body_pose.append(self.body_pose[k])
                continue
            try:
                clip = read_amass(p)
                n = clip.poses.shape[0]
                if n < self.window:
                    raise InputError(p, f"clip has {n} frames, fewer than one window ({self.window})")
            except InputError as e:
                if single:
                    raise
                _warn(f"skipping {e}")
                continue
            go, bp, tr = clip_tensors(clip, dtype)
            with torch.no_grad():
                out = body_model(torch.zeros(body_model.num_betas, dtype=dtype), go, bp, tr,
                                 return_vertices=False)
            joints = out.joints[:, :NUM_BODY_JOINTS]
            if refloor:
                joints = joints - torch.tensor([0.0, 0.0, mean_shape_floor(joints, clip.fps, sole)],
                                               dtype=joints.dtype)
            loaded[p] = len(self.paths)
            self.paths.append(p)
            self.joints_w.append(joints.float().contiguous())
            self.R_global_w.append(out.R_global[:, :NUM_BODY_JOINTS].float().contiguous())
            self.body_pose.append(torch.as_tensor(clip.poses[:, 3:66].reshape(n, 21, 3), dtype=torch.float32))
        if not self.paths:
            raise InputError(Path(clip_paths[0]).parent if clip_paths else None,
                             f"no usable clip of at least {self.window} frames")
        gen = generator if generator is not None else torch.Generator().manual_seed(0)
        self._seed = int(torch.randint(0, 2 ** 62, (1,), generator=gen).item())
        self.set_epoch(0)

    # -- sampling --------------------------------------------------------------------------------
    def set_epoch(self, epoch: int) -> None:
        """Draw the window starts of ``epoch`` (deterministic given the generator's seed)."""
        g = torch.Generator().manual_seed(self._seed + int(epoch))
        self.epoch = int(epoch)
        n_clips, n_items = len(self.joints_w), self.windows_per_clip
        length = torch.tensor([j.shape[0] for j in self.joints_w], dtype=torch.float64)[:, None]
        u = torch.rand(n_clips, n_items, generator=g, dtype=torch.float64)
        if self.speed_range is None:
            max_start = length - self.window + 1
            self._starts = torch.minimum((u * max_start).floor().long(), (max_start - 1).long())
            self._speeds = None
            return
        lo, hi = self.speed_range
        v = torch.rand(n_clips, n_items, generator=g, dtype=torch.float64)
        speed = torch.exp(math.log(lo) + v * (math.log(hi) - math.log(lo)))
        span = self.window - 1
        speed = torch.minimum(speed, (length - 1) / max(span, 1))  # the window must fit the clip
        self._speeds = speed
        self._starts = u * (length - 1 - speed * span)  # float start times

    def __len__(self) -> int:
        return len(self.paths) * self.windows_per_clip

    def window_at(self, clip: int, start: int) -> dict[str, Any]:
        """The item of ``clip`` starting at frame ``start``."""
        sl = slice(start, start + self.window)
        joints, R_g, _ = canonicalize_motion(self.joints_w[clip][sl], self.R_global_w[clip][sl])
        return {"x": motion_features(R_g, joints).float(), "body_pose": self.body_pose[clip][sl],
                "clip": clip}

    def window_at_speed(self, clip: int, start: float, speed: float) -> dict[str, Any]:
        """The item of ``clip`` whose frame ``k`` is the clip at time ``start + speed * k``."""
        t = start + speed * torch.arange(self.window, dtype=torch.float64)
        n = self.joints_w[clip].shape[0]
        i0 = t.floor().long().clamp(0, n - 1)
        i1 = (i0 + 1).clamp(max=n - 1)
        a = (t - i0.double()).float()
        J, R, bp = self.joints_w[clip], self.R_global_w[clip], self.body_pose[clip]
        joints = J[i0] + (J[i1] - J[i0]) * a[:, None, None]
        R_t = rot.slerp_matrices(R, t)
        qp = rot.axis_angle_to_quaternion(bp)
        bp_t = rot.quaternion_to_axis_angle(rot.quaternion_slerp(qp[i0], qp[i1], a[:, None, None].expand(-1, qp.shape[1], 1)))
        joints, R_g, _ = canonicalize_motion(joints, R_t)
        return {"x": motion_features(R_g, joints).float(), "body_pose": bp_t.float(), "clip": clip}

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not 0 <= i < len(self):
            raise IndexError(i)
        c, k = divmod(i, self.windows_per_clip)
        if self._speeds is None:
            return self.window_at(c, int(self._starts[c, k]))
        return self.window_at_speed(c, float(self._starts[c, k]), float(self._speeds[c, k]))

    # -- statistics ------------------------------------------------------------------------------
    def all_windows(self, clip: int, stride: int = 1) -> Tensor:
        """Every window of a clip (starts ``0, stride, ...``), flattened: ``(W, window, 198)``."""
        J, R = self.joints_w[clip], self.R_global_w[clip]
        starts = torch.arange(0, J.shape[0] - self.window + 1, stride)
        idx = starts[:, None] + torch.arange(self.window)[None]
        joints, R_g, _ = canonicalize_motion(J[idx], R[idx])
        return flatten_features(motion_features(R_g, joints))


def feature_stats(dataset: MotionWindowDataset, stride: int = 1, min_std: float = 1e-4
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std ``(198,)`` float32 of the canonical features over every window of every clip.

    With ``stride = 1`` this is the expectation over the uniformly random windows the dataset
    draws (each frame of each clip counted in all windows holding it). ``std`` is clamped to
    ``min_std``.
    """
    s = torch.zeros(0, dtype=torch.float64)
    s2 = s
    count = 0
    for c in range(len(dataset.paths)):
        x = dataset.all_windows(c, stride).double()
        x = x.reshape(-1, x.shape[-1])
        if s.numel() == 0:
            s = torch.zeros(x.shape[-1], dtype=torch.float64)
            s2 = torch.zeros_like(s)
        s += x.sum(0)
        s2 += (x * x).sum(0)
        count += x.shape[0]
    mean = s / count
    var = (s2 / count - mean * mean).clamp_min(0)
    std = var.sqrt().clamp_min(min_std)
    return mean.float().numpy(), std.float().numpy()


def matches(path: str | Path, patterns: Sequence[str]) -> bool:
    """Whether the clip's file stem (no folder, no ``.npz``) matches one of the glob ``patterns``
    (:func:`fnmatch.fnmatchcase`, e.g. ``"dataset-2_*_00[123]"``)."""
    stem = Path(path).stem
    return any(fnmatch.fnmatchcase(stem, p) for p in patterns)


def assign_splits(paths: Sequence[str | Path], val_fraction: float = 0.2, seed: int = 0,
                  val_pool: Sequence[str] = ("*",), test: Sequence[str] = ()) -> dict[str, list[Path]]:
    """Train / validation / test clips by file: ``{"train": [...], "val": [...], "test": [...]}``.

    Clips whose stem matches a ``test`` pattern are the test split, never trained or tuned on.
    Of the rest, those matching a ``val_pool`` pattern are split by :func:`split_clips`
    (``val_fraction``, ``seed``); the others all train. With the defaults this is
    ``split_clips`` of every clip. Because ``split_clips`` sees only the pool, adding clips
    outside the pool (another data set) leaves the pool's validation split unchanged.
    """
    ps = sorted(Path(p) for p in paths)
    test_p = [p for p in ps if matches(p, test)]
    rest = [p for p in ps if not matches(p, test)]
    pool = [p for p in rest if matches(p, val_pool)]
    other = [p for p in rest if not matches(p, val_pool)]
    if pool and val_fraction > 0:
        train, val = split_clips(pool, val_fraction, seed)
    else:
        train, val = list(pool), []
    return {"train": sorted(train + other), "val": val, "test": test_p}


def split_clips(paths: Sequence[str | Path], val_fraction: float = 0.2, seed: int = 0
                ) -> tuple[list[Path], list[Path]]:
    """Split clips by file: ``(train, val)``, each sorted; no clip is in both.

    ``round(len * val_fraction)`` validation clips (at least one when ``val_fraction > 0`` and
    there are two or more clips), chosen by ``numpy.random.default_rng(seed)``.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1) (got {val_fraction})")
    ps = sorted(Path(p) for p in paths)
    n_val = int(round(len(ps) * val_fraction))
    if val_fraction > 0 and len(ps) >= 2:
        n_val = min(max(n_val, 1), len(ps) - 1)
    perm = np.random.default_rng(seed).permutation(len(ps))
    val_idx = set(perm[:n_val].tolist())
    return ([p for i, p in enumerate(ps) if i not in val_idx], [p for i, p in enumerate(ps) if i in val_idx])
