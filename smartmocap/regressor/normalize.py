"""The regressor's input: keypoints made intrinsics-free and normalized by their detection box.

For one view, pixels ``(u, v)`` are undistorted and mapped through ``K^-1`` to normalized image
coordinates ``x_n = (X/Z, Y/Z)`` of the camera frame, so the same body seen through two lenses
gives the same numbers. Per frame, the box of the detected points (confidence > 0) in those
coordinates gives a centre ``c (2,)`` and a scale ``s`` (the box's larger side); each point is
fed as ``((x_n - c) / s, conf)`` and the frame's box as ``(c_x, c_y, log s)``, so that the depth
(``~ body size / s``) and the off-centre view direction (``c``) stay recoverable. A frame with
fewer than :data:`MIN_POINTS` detected points is masked (all its points zero) and takes the box
of the nearest frame that has one.

Shapes: ``kp2d (..., T, 28, 3)`` pixels + confidence in the union layout (``layout.py``),
``K (..., 3, 3)`` -> ``points (..., T, 28, 3)``, ``box (..., T, 3)``, ``frame_ok (..., T)`` bool.
"""

from __future__ import annotations

import torch
from torch import Tensor

from smartmocap.geometry.cameras import undistort_pixels

MIN_POINTS = 4
"""Fewest detected points for a frame to count as a detection."""
MIN_SCALE = 1e-3
"""Lower bound of the box scale in normalized image coordinates (a ~2-pixel box at f = 1000)."""


def pixels_to_normalized(uv: Tensor, K: Tensor, dist: Tensor | None = None) -> Tensor:
    """``uv (..., N, 2)`` pixels -> ``(..., N, 2)`` normalized image coordinates (``K^-1``, undistorted).

    ``K (..., 3, 3)`` and ``dist (..., 5) | None`` broadcast over the leading dims of ``uv``.
    """
    if dist is not None and bool((dist != 0).any()):
        uv = undistort_pixels(uv, K, dist)
    fx, fy = K[..., 0, 0, None], K[..., 1, 1, None]
    cx, cy = K[..., 0, 2, None], K[..., 1, 2, None]
    skew = K[..., 0, 1, None]
    y = (uv[..., 1] - cy) / fy
    x = (uv[..., 0] - cx - skew * y) / fx
    return torch.stack([x, y], -1)


def fill_nearest(values: Tensor, ok: Tensor) -> Tensor:
    """``values (..., T, D)`` with rows where ``ok (..., T)`` is False replaced by the nearest ok row
    in time (ties: the earlier); rows of sequences with no ok frame are left as they are."""
    T = ok.shape[-1]
    t = torch.arange(T, device=ok.device)
    big = torch.full_like(t, 10 * T + 10)
    # index of the last ok frame at or before t, and the first at or after t
    prev = torch.where(ok, t.expand_as(ok), -big.expand_as(ok)).cummax(-1).values
    nxt = torch.where(ok, t.expand_as(ok), big.expand_as(ok)).flip(-1).cummin(-1).values.flip(-1)
    use_prev = (t - prev) <= (nxt - t)
    idx = torch.where(use_prev, prev, nxt).clamp(0, T - 1)
    filled = torch.gather(values, -2, idx[..., None].expand(values.shape))
    any_ok = ok.any(-1, keepdim=True)
    return torch.where((ok | ~any_ok)[..., None], values, filled)


def normalize_keypoints(kp2d: Tensor, K: Tensor, dist: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
    """Network input of one view's keypoints (module docstring).

    ``kp2d (..., T, P, 3)`` pixels + confidence (0 = not detected), ``K (..., 3, 3)``,
    ``dist (..., 5) | None`` -> ``points (..., T, P, 3)``, ``box (..., T, 3)``, ``frame_ok (..., T)``.
    """
    conf = kp2d[..., 2].clamp(0.0, 1.0)
    det = (conf > 0) & torch.isfinite(kp2d[..., :2]).all(-1)
    conf = torch.where(det, conf, torch.zeros_like(conf))
    uv = torch.where(det[..., None], kp2d[..., :2], torch.zeros_like(kp2d[..., :2]))
    Kb = K[..., None, :, :]  # (..., 1, 3, 3): one per view, broadcast over T
    db = None if dist is None else dist[..., None, :]
    xn = pixels_to_normalized(uv, Kb, db)  # (..., T, P, 2)
    frame_ok = det.sum(-1) >= MIN_POINTS
    inf = torch.tensor(float("inf"), dtype=xn.dtype, device=xn.device)
    lo = torch.where(det[..., None], xn, inf).amin(-2)  # (..., T, 2)
    hi = torch.where(det[..., None], xn, -inf).amax(-2)
    centre = torch.where(frame_ok[..., None], 0.5 * (lo + hi), torch.zeros_like(lo))
    scale = torch.where(frame_ok, (hi - lo).amax(-1), torch.ones_like(lo[..., 0])).clamp_min(MIN_SCALE)
    box = torch.cat([centre, scale.log()[..., None]], -1)  # (..., T, 3)
    box = fill_nearest(box, frame_ok)
    rel = (xn - box[..., None, :2]) / box[..., None, 2:].exp()
    keep = det & frame_ok[..., None]
    points = torch.cat([rel, conf[..., None]], -1) * keep[..., None]
    return points, box, frame_ok
