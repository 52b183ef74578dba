"""Dependency-light rendering with OpenCV: shaded meshes (painter's algorithm) and keypoint overlays.

Cameras follow the project convention (OpenCV axes, world-to-camera ``x_c = R_w2c @ x_w + t_w2c``,
pixel ``u = K @ x_c / z``). Images are ``uint8 (H, W, 3)`` in RGB order.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from smartmocap.io.formats import KeypointFormat, get_format


def _np(a) -> np.ndarray:
    if hasattr(a, "detach"):
        a = a.detach().cpu().numpy()
    return np.asarray(a, dtype=np.float64)


def render_mesh(vertices, faces, K, image_size: tuple[int, int], R_w2c=None, t_w2c=None,
                color: Sequence[float] = (0.72, 0.75, 0.85), background=None,
                light_dir_c: Sequence[float] = (-0.3, 0.5, 1.0), ambient: float = 0.3) -> np.ndarray:
    """Render a triangle mesh with Lambert shading.

    ``vertices (V, 3)`` world points (camera frame when ``R_w2c``/``t_w2c`` are None),
    ``faces (F, 3)``, ``K (3, 3)``, ``image_size (width, height)``; ``color`` RGB in [0, 1];
    ``background``: an ``(H, W, 3)`` uint8 image to draw onto, an RGB triple in [0, 255], or None
    (white). ``light_dir_c``: direction the light travels, camera frame (default: from the
    camera, above left). Faces are sorted back to front and filled (painter's algorithm);
    triangles behind the camera are skipped. -> ``uint8 (H, W, 3)``.
    """
    w, h = int(image_size[0]), int(image_size[1])
    if background is None:
        img = np.full((h, w, 3), 255, np.uint8)
    elif np.ndim(background) == 1:
        img = np.empty((h, w, 3), np.uint8)
        img[:] = np.asarray(background, dtype=np.uint8)
    else:
        img = np.ascontiguousarray(np.asarray(background, dtype=np.uint8)).copy()
        if img.shape != (h, w, 3):
            raise ValueError(f"background has shape {img.shape}; expected {(h, w, 3)}")
    v = _np(vertices)
    f = np.asarray(_np(faces), dtype=np.int64)
    K = _np(K)
    if R_w2c is not None:
        v = v @ _np(R_w2c).T + (_np(t_w2c) if t_w2c is not None else 0.0)
    tri = v[f]  # (F, 3, 3)
    z = tri[..., 2]
    keep = np.all(z > 1e-3, axis=1)
    tri, z = tri[keep], z[keep]
    if len(tri) == 0:
        return img
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    centre = tri.mean(1)
    facing = np.einsum("ij,ij->i", n, centre) < 0  # towards the camera
    tri, z, n = tri[facing], z[facing], n[facing]
    light = -np.asarray(light_dir_c, dtype=np.float64)
    light /= np.linalg.norm(light)
    shade = ambient + (1.0 - ambient) * np.clip(n @ light, 0.0, 1.0)
    uv = tri @ K.T
    uv = uv[..., :2] / uv[..., 2:3]
    order = np.argsort(-z.mean(1), kind="stable")
    col = np.asarray(color, dtype=np.float64) * 255.0
    pts = np.round(uv * 16.0).astype(np.int32)  # 4 bits of sub-pixel precision
    for i in order:
        c = tuple(float(x) for x in np.clip(col * shade[i], 0, 255))
        cv2.fillConvexPoly(img, pts[i], c, lineType=cv2.LINE_AA, shift=4)
    return img


def _color(i: int, n: int) -> tuple[int, int, int]:
    hue = int(180 * i / max(n, 1))
    bgr = cv2.cvtColor(np.uint8([[[hue, 220, 230]]]), cv2.COLOR_HSV2RGB)[0, 0]
    return int(bgr[0]), int(bgr[1]), int(bgr[2])


def draw_keypoints(image: np.ndarray, kp2d, fmt: str | KeypointFormat, min_conf: float = 0.1,
                   radius: int = 4, thickness: int = 2) -> np.ndarray:
    """Draw 2D keypoints ``kp2d (K, 3)`` (u, v, confidence; or ``(K, 2)``) with the format's edges.

    Points with confidence below ``min_conf`` or non-finite are skipped. Returns a new image.
    """
    f = get_format(fmt) if isinstance(fmt, str) else fmt
    kp = _np(kp2d)
    if kp.shape[0] != f.num_keypoints:
        raise ValueError(f"{f.name} has {f.num_keypoints} keypoints; got {kp.shape[0]}")
    conf = kp[:, 2] if kp.shape[1] > 2 else np.ones(len(kp))
    ok = np.isfinite(kp[:, :2]).all(1) & (conf >= min_conf)
    out = np.ascontiguousarray(image).copy()
    for e, (a, b) in enumerate(f.edges):
        if ok[a] and ok[b]:
            pa = tuple(int(round(x)) for x in kp[a, :2])
            pb = tuple(int(round(x)) for x in kp[b, :2])
            cv2.line(out, pa, pb, _color(e, len(f.edges)), thickness, cv2.LINE_AA)
    for i in np.flatnonzero(ok):
        p = tuple(int(round(x)) for x in kp[i, :2])
        cv2.circle(out, p, radius, (255, 255, 255), -1, cv2.LINE_AA)
        cv2.circle(out, p, radius, (20, 20, 20), 1, cv2.LINE_AA)
    return out
