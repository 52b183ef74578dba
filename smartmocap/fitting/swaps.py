"""Left/right swaps of the detections, found against the fitted body and undone.

A detector looking at a person's back often labels the left limbs as the right ones for a run of
frames. Before the final stage the fit has a body that the other views and frames agree on, so
each view's detections in each frame are tested against it twice: as they are, and with every
``left_*`` keypoint exchanged with its ``right_*`` counterpart (``io/formats.py``
``side_permutation``). Where
the exchanged detections reproject much closer to the body (:func:`find_swaps`: the median
residual over the sided keypoints below ``ratio`` times the unexchanged one, and at least
``min_px`` better), that view's frame is taken as swapped and its detections exchanged
(:func:`unswap`). A camera found swapped in most of its frames is left as it is and reported:
then the body, not the detector, is more likely mirrored in that view.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import Tensor

from smartmocap.fitting.data import FitData
from smartmocap.fitting.problem import EnergyContext
from smartmocap.fitting.state import State
from smartmocap.geometry.cameras import project
from smartmocap.io.formats import get_format, side_permutation


@dataclass
class SwapConfig:
    """Finding and undoing left/right swaps before the final stage (module docstring)."""

    enabled: bool = True
    """Test every view's frames for a left/right swap and undo the swaps found."""
    ratio: float = 0.5
    """A frame is swapped when the exchanged detections' median residual is below this share of
    the detections' own."""
    min_px: float = 10.0
    """... and at least this many pixels lower (noise-level differences are not swaps)."""
    max_share: float = 0.5
    """A camera with more of its frames found swapped than this is left alone (reported)."""
    min_points: int = 4
    """Sided keypoints that must be observed in a frame to test it."""

    def validate(self) -> None:
        if not 0.0 < self.ratio < 1.0:
            raise ValueError(f"swaps.ratio must be in (0, 1) (got {self.ratio!r})")
        if not self.min_px >= 0.0:
            raise ValueError(f"swaps.min_px must be >= 0 (got {self.min_px!r})")
        if not 0.0 < self.max_share <= 1.0:
            raise ValueError(f"swaps.max_share must be in (0, 1] (got {self.max_share!r})")
        if self.min_points < 1:
            raise ValueError(f"swaps.min_points must be >= 1 (got {self.min_points!r})")


def _median_residual(pred: Tensor, obs: Tensor, valid: Tensor) -> Tensor:
    """Median over K of ``||pred - obs||`` where ``valid``: ``(C, T, K, 2)``, mask ``(C, T, K)`` ->
    ``(C, T)`` (NaN where nothing is valid)."""
    r = (pred - obs).norm(dim=-1)
    r = torch.where(valid, r, torch.full_like(r, float("nan")))
    return r.nanmedian(dim=-1).values


def find_swaps(kp2d_pred: Tensor, kp2d_obs: Tensor, conf: Tensor, perm: Tensor, cfg: SwapConfig
               ) -> tuple[Tensor, Tensor]:
    """``kp2d_pred (C, T, K, 2)`` the body's reprojection, ``kp2d_obs (C, T, K, 2)`` / ``conf (C,
    T, K)`` the detections, ``perm (K,)`` -> ``(swapped (C, T) bool, kept_cameras (C,) bool)``:
    the frames whose exchanged detections fit the body better (module docstring), and which
    cameras' findings are applied (False: found swapped in more than ``max_share`` of its tested
    frames; those cameras' ``swapped`` rows are all False)."""
    sided = perm != torch.arange(perm.shape[0], device=perm.device)  # (K,)
    obs_sw, conf_sw = kp2d_obs[..., perm, :], conf[..., perm]
    valid = (conf > 0) & (conf_sw > 0) & sided  # the same points observed both ways
    enough = valid.sum(-1) >= cfg.min_points  # (C, T)
    r_as_is = _median_residual(kp2d_pred, kp2d_obs, valid)
    r_swapped = _median_residual(kp2d_pred, obs_sw, valid)
    swapped = enough & (r_swapped < cfg.ratio * r_as_is) & (r_as_is - r_swapped >= cfg.min_px)
    tested = enough.sum(-1).clamp_min(1)
    kept = swapped.sum(-1) <= cfg.max_share * tested
    return swapped & kept[:, None], kept


def unswap(data: FitData, swapped: Tensor, perm: Tensor) -> FitData:
    """``data`` with the detections of every swapped ``(C, T)`` frame exchanged left for right."""
    m = swapped.to(data.kp2d.device)
    kp2d = torch.where(m[..., None, None], data.kp2d[..., perm, :], data.kp2d)
    conf = torch.where(m[..., None], data.conf[..., perm], data.conf)
    return replace(data, kp2d=kp2d, conf=conf)


def fix_swaps(state: State, data: FitData, ctx: EnergyContext, cfg: SwapConfig) -> tuple[FitData, dict]:
    """``data`` with the left/right swaps found against ``state`` (one whole-sequence problem)
    undone -> ``(data, info)``; ``info``: frames unswapped per camera and the cameras left alone.
    Unchanged (``info`` says why) when off, for a multi-problem state, or when the keypoint
    format has no sided points."""
    if not cfg.enabled:
        return data, {"enabled": False}
    perm = torch.tensor(side_permutation(get_format(data.keypoint_format).names), device=data.kp2d.device)
    if state.transl.shape[0] != 1 or bool((perm == torch.arange(perm.shape[0], device=perm.device)).all()):
        return data, {"enabled": True, "tested": False}
    T = data.kp2d.shape[-3]
    with torch.no_grad():
        problem = state.problem(data.moving, data.K)
        kp = problem.posed(ctx, soles=False)["kp3d"][:, None, :T]  # (1, 1, T, K, 3)
        R, t = problem.rig()
        uv, depth = project(kp, R[:, :, :T], t[:, :, :T], problem.rig.intrinsics()[:, :, None],
                            data.dist[None, :, None])
    valid = ctx.keypoint_valid & ctx.keypoint_valid[perm]  # (K,): both sides have a body counterpart
    conf = data.conf * valid * (depth[0] > 0)
    swapped, kept = find_swaps(uv[0], data.kp2d, conf, perm, cfg)
    info = {"enabled": True, "tested": True,
            "unswapped_frames": {n: int(swapped[c].sum()) for c, n in enumerate(data.camera_names)},
            "cameras_left_alone": [n for c, n in enumerate(data.camera_names) if not bool(kept[c])]}
    return unswap(data, swapped, perm), info
