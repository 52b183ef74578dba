"""Pinhole cameras with OpenCV distortion: projection, look-at, intrinsics. Torch, differentiable.

Conventions (docs/FORMATS.md): OpenCV camera axes (x right, y down, z forward); extrinsics are
world-to-camera, ``x_cam = R_w2c @ x_world + t_w2c``; camera centre ``c = -R_w2c^T @ t_w2c``.
Pixel centres are at integer coordinates (OpenCV). Distortion is OpenCV's 5-coefficient model
``(k1, k2, p1, p2, k3)``.

Broadcasting: camera tensors carry leading dims ``...`` (e.g. ``(C, T)``); point sets carry one
more axis ``N`` before the coordinate: ``points_w (..., N, 3)`` with ``R_w2c (..., 3, 3)``,
``t_w2c (..., 3)``, ``K (..., 3, 3)``, ``dist (..., 5)``. The exception is
:func:`distort_normalized`, which is element-wise: ``xy (..., 2)`` against ``dist (..., 5)``
with ordinary right-aligned broadcasting (insert the ``N`` axis yourself).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

DEFAULT_MIN_DEPTH = 1e-6
"""Depth (m) that :func:`project` divides by at most-near points: ``max(depth, min_depth)``."""


def world_to_camera(points_w: Tensor, R_w2c: Tensor, t_w2c: Tensor) -> Tensor:
    """Points into the camera frame. ``(..., N, 3), (..., 3, 3), (..., 3) -> (..., N, 3)``."""
    return points_w @ R_w2c.transpose(-1, -2) + t_w2c[..., None, :]


def camera_center(R_w2c: Tensor, t_w2c: Tensor) -> Tensor:
    """Camera centre in the world, ``c = -R^T t``. ``(..., 3, 3), (..., 3) -> (..., 3)``."""
    return -(R_w2c.transpose(-1, -2) @ t_w2c[..., None])[..., 0]


def pose_from_center(R_w2c: Tensor, center_w: Tensor) -> Tensor:
    """Translation of a camera with rotation ``R_w2c`` at ``center_w``: ``t = -R c``.

    ``(..., 3, 3), (..., 3) -> t_w2c (..., 3)``.
    """
    return -(R_w2c @ center_w[..., None])[..., 0]


def _as_dist5(dist: Tensor) -> Tensor:
    """Accept ``(..., 4)`` (k3 = 0) or ``(..., 5)`` coefficients; return ``(..., 5)``."""
    n = dist.shape[-1]
    if n == 5:
        return dist
    if n == 4:
        return torch.cat([dist, torch.zeros_like(dist[..., :1])], -1)
    raise ValueError(f"distortion must have 4 or 5 coefficients (k1, k2, p1, p2[, k3]); got {n}")


def distort_normalized(xy: Tensor, dist: Tensor) -> Tensor:
    """OpenCV radial-tangential distortion of normalized image coordinates.

    ``xy (..., 2)`` (``x/z, y/z``), ``dist (..., 5)`` = ``(k1, k2, p1, p2, k3)`` broadcast
    element-wise against ``xy`` -> distorted ``(..., 2)``::

        r2 = x^2 + y^2,  radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
        x' = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
        y' = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
    """
    dist = _as_dist5(dist)
    k1, k2, p1, p2, k3 = dist.unbind(-1)
    x, y = xy.unbind(-1)
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return torch.stack([xd, yd], -1)


def _apply_K(xy: Tensor, K: Tensor) -> Tensor:
    """Normalized ``(..., N, 2)`` -> pixels with ``K (..., 3, 3)`` (last row ``[0, 0, 1]``)."""
    return xy @ K[..., :2, :2].transpose(-1, -2) + K[..., None, :2, 2]


def _apply_K_inv(uv: Tensor, K: Tensor) -> Tensor:
    """Pixels ``(..., N, 2)`` -> normalized coordinates (upper-triangular ``K``, skew allowed)."""
    fx, s, cx = K[..., None, 0, 0], K[..., None, 0, 1], K[..., None, 0, 2]
    fy, cy = K[..., None, 1, 1], K[..., None, 1, 2]
    y = (uv[..., 1] - cy) / fy
    x = (uv[..., 0] - cx - s * y) / fx
    return torch.stack([x, y], -1)


def project(points_w: Tensor, R_w2c: Tensor, t_w2c: Tensor, K: Tensor, dist: Tensor | None = None,
            min_depth: float = DEFAULT_MIN_DEPTH) -> tuple[Tensor, Tensor]:
    """Project world points to pixels.

    ``points_w (..., N, 3)``, ``R_w2c (..., 3, 3)``, ``t_w2c (..., 3)``, ``K (..., 3, 3)``,
    ``dist (..., 5) | None`` -> ``uv (..., N, 2)`` pixels, ``depth (..., N)`` (camera z).

    The division uses ``max(depth, min_depth)`` so points at or behind the camera give finite
    (meaningless) pixels; ``depth`` is returned unclamped so callers can mask ``depth <= 0``.
    Matches ``cv2.projectPoints`` for points in front of the camera.
    """
    p_c = world_to_camera(points_w, R_w2c, t_w2c)
    depth = p_c[..., 2]
    xy = p_c[..., :2] / depth.clamp_min(min_depth)[..., None]
    if dist is not None:
        xy = distort_normalized(xy, _as_dist5(dist)[..., None, :])
    return _apply_K(xy, K), depth


def undistort_pixels(uv: Tensor, K: Tensor, dist: Tensor | None, iters: int = 10) -> Tensor:
    """Remove lens distortion from pixel coordinates (iterative inverse of the OpenCV model).

    ``uv (..., N, 2)``, ``K (..., 3, 3)``, ``dist (..., 5) | None`` -> undistorted pixels
    ``(..., N, 2)`` under the same ``K``. Runs ``iters`` Newton steps on
    ``distort_normalized(x) = x_d`` starting from ``x = x_d`` (quadratic convergence: 10 steps
    reach float64 precision for ordinary lenses, where OpenCV's 5 fixed-point steps are still
    ~0.1 px off in strongly distorted corners). Points beyond the model's fold (where the
    distortion stops being invertible) have no meaningful inverse.
    """
    if dist is None:
        return uv
    d = _as_dist5(dist)[..., None, :]
    k1, k2, p1, p2, k3 = d.unbind(-1)
    xd, yd = _apply_K_inv(uv, K).unbind(-1)
    x, y = xd, yd
    for _ in range(iters):
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
        fx = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
        fy = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
        j_xx = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
        j_xy = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
        j_yy = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
        det = j_xx * j_yy - j_xy * j_xy
        det = torch.where(det.abs() < 1e-12, torch.full_like(det, 1e-12), det)
        x = x - (j_yy * fx - j_xy * fy) / det
        y = y - (j_xx * fy - j_xy * fx) / det
    return _apply_K(torch.stack([x, y], -1), K)


def look_at(center_w: Tensor, target_w: Tensor,
            up_w: Tensor | Sequence[float] = (0.0, 0.0, 1.0)) -> tuple[Tensor, Tensor]:
    """Camera at ``center_w`` looking at ``target_w`` with ``up_w`` pointing image-up.

    ``center_w (..., 3)``, ``target_w (..., 3)``, ``up_w (..., 3)`` -> ``R_w2c (..., 3, 3)``,
    ``t_w2c (..., 3)``. OpenCV axes: camera z = unit(target - centre), x = unit(z x up) (image
    right), y = z x x (image down, i.e. ``-up`` projected). The rows of ``R_w2c`` are the camera
    axes in world coordinates. When the viewing direction is (anti)parallel to ``up_w`` the up
    vector is replaced by world +Y (or +X if the view is along Y).
    """
    center_w = torch.as_tensor(center_w)
    target_w = torch.as_tensor(target_w, dtype=center_w.dtype, device=center_w.device)
    up = torch.as_tensor(up_w, dtype=center_w.dtype, device=center_w.device)
    z = torch.nn.functional.normalize(target_w - center_w, dim=-1)
    up = up.expand_as(z)
    x = torch.cross(z, up, dim=-1)
    degenerate = x.norm(dim=-1, keepdim=True) < 1e-6 * up.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    ey = torch.tensor([0.0, 1.0, 0.0], dtype=z.dtype, device=z.device).expand_as(z)
    ex = torch.tensor([1.0, 0.0, 0.0], dtype=z.dtype, device=z.device).expand_as(z)
    alt_up = torch.where(z[..., 1:2].abs() < 0.9, ey, ex)
    x = torch.where(degenerate, torch.cross(z, alt_up, dim=-1), x)
    x = torch.nn.functional.normalize(x, dim=-1)
    y = torch.cross(z, x, dim=-1)
    R_w2c = torch.stack([x, y, z], dim=-2)
    return R_w2c, pose_from_center(R_w2c, center_w)


def intrinsics(fx: Tensor | float, fy: Tensor | float, cx: Tensor | float, cy: Tensor | float,
               dtype: torch.dtype | None = None) -> Tensor:
    """Intrinsic matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``; scalars or ``(...)`` tensors
    broadcast together -> ``(..., 3, 3)``. ``dtype`` defaults to the tensors' or torch's default."""
    vals = [fx, fy, cx, cy]
    if dtype is None:
        tens = [v for v in vals if isinstance(v, Tensor)]
        dtype = tens[0].dtype if tens else torch.get_default_dtype()
        if not dtype.is_floating_point:
            dtype = torch.get_default_dtype()
    fx, fy, cx, cy = torch.broadcast_tensors(*(torch.as_tensor(v, dtype=dtype) for v in vals))
    o, i = torch.zeros_like(fx), torch.ones_like(fx)
    return torch.stack([fx, o, cx, o, fy, cy, o, o, i], -1).reshape(fx.shape + (3, 3))


def intrinsics_from_fov(fov_deg: float, image_size: Sequence[int],
                        dtype: torch.dtype | None = None) -> Tensor:
    """Square-pixel intrinsics from the HORIZONTAL field of view. ``-> (3, 3)``.

    ``image_size = (width, height)`` in pixels; ``fx = fy = (width / 2) / tan(fov / 2)``; the
    principal point is the exact image centre under OpenCV's pixel convention,
    ``((width - 1) / 2, (height - 1) / 2)``.
    """
    if not 0.0 < float(fov_deg) < 180.0:
        raise ValueError(f"field of view must be in (0, 180) degrees; got {fov_deg}")
    w, h = (float(s) for s in image_size)
    if w <= 0 or h <= 0:
        raise ValueError(f"image size must be positive (width, height); got {tuple(image_size)}")
    f = 0.5 * w / math.tan(math.radians(float(fov_deg)) / 2.0)
    return intrinsics(f, f, (w - 1.0) / 2.0, (h - 1.0) / 2.0, dtype=dtype)
