"""A CPU triangle rasterizer with a z-buffer, in numpy, and Lambert shading with a headlight.

Conventions (the project's, ``render/painter.py``): camera-frame points use OpenCV axes (x right,
y down, z forward); a pixel is ``u = K @ x_c / z``; **pixel (col x, row y) has its centre at the
integer coordinates (x, y)** (so an image of width W spans ``-0.5 .. W - 0.5``). A pixel is
covered by a triangle when its centre lies inside the triangle or on its boundary (within
``1e-9`` of a barycentric coordinate): two triangles sharing an edge both cover the pixel centres
on it, and the z-buffer keeps the nearer one, so a closed mesh has no cracks.

Depth is perspective-correct: ``1/z`` is interpolated linearly in screen space and the
barycentric coordinates returned are those of the 3D point (``b_i / z_i`` renormalized). The
z-buffer keeps, per pixel, the fragment with the smallest ``z``, whatever the drawing order.
Triangles with a vertex nearer than ``near`` (or behind the camera) are dropped, not clipped;
front faces are those wound clockwise on screen (image y down), i.e. counter-clockwise seen from
the camera with y up, which is the body model's outward winding (``cross(v1 - v0, v2 - v0)``
points out of the body).

The work is vectorized: every row of every triangle's bounding box gets its span of columns
(scanline bounds from the edge equations, with a margin), the pixels of all spans are tested at
once against the exact rule above, in chunks of about ``chunk`` candidates. Results are
kept only for the region the triangles touch (:class:`Fragments` ``x0, y0``), so a body that
fills a tenth of a 1080p frame costs a tenth of the frame.

Pure functions; shapes in the docstrings (``V`` vertices, ``F`` faces, ``H x W`` image).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

EPS_BARY = 1e-9
"""Tolerance on a barycentric coordinate for a pixel centre on a triangle's boundary."""


@dataclass(frozen=True)
class Fragments:
    """What a rasterization leaves per pixel, over the region ``[y0:y0+h, x0:x0+w]`` of the image.

    ``depth (h, w)`` float32 camera z of the nearest surface (``inf`` where nothing), ``face (h, w)``
    int32 index into the faces given (``-1`` where nothing), ``bary (h, w, 3)`` float32
    perspective-correct barycentric coordinates of the point in that face (0 where nothing).
    """

    x0: int
    y0: int
    depth: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    size: tuple[int, int]
    """The whole image, ``(width, height)``."""

    @property
    def mask(self) -> np.ndarray:
        """``(h, w)`` bool: covered pixels of the region."""
        return self.face >= 0

    @property
    def region(self) -> tuple[slice, slice]:
        """``(rows, cols)`` slices of the region in the whole image."""
        h, w = self.face.shape
        return slice(self.y0, self.y0 + h), slice(self.x0, self.x0 + w)

    def full(self, name: str) -> np.ndarray:
        """One field (``depth``, ``face``, ``bary`` or ``mask``) over the whole ``(H, W, ...)`` image."""
        part = getattr(self, name)
        fill = {"depth": np.inf, "face": -1, "bary": 0.0, "mask": False}[name]
        w, h = self.size
        out = np.full((h, w) + part.shape[2:], fill, dtype=part.dtype)
        out[self.region] = part
        return out


def empty_fragments(size: tuple[int, int]) -> Fragments:
    """Fragments of nothing drawn, for an image ``size (width, height)``."""
    return Fragments(0, 0, np.zeros((0, 0), np.float32), np.zeros((0, 0), np.int32), np.zeros((0, 0, 3), np.float32),
                     (int(size[0]), int(size[1])))


def project(points_c: np.ndarray, K: np.ndarray, dist: np.ndarray | None = None) -> np.ndarray:
    """Pixels of camera-frame points: ``points_c (..., 3)``, ``K (3, 3)``, ``dist``: OpenCV's
    ``(k1, k2, p1, p2[, k3])`` or None -> ``(..., 2)``. Points at ``z <= 0`` give meaningless values
    (callers filter them by ``z``)."""
    p = np.asarray(points_c, np.float64)
    K = np.asarray(K, np.float64)
    z = p[..., 2:3]
    z = np.where(np.abs(z) < 1e-12, 1e-12, z)
    xy = p[..., :2] / z
    if dist is not None and np.any(np.asarray(dist) != 0):
        d = np.zeros(5)
        d[:len(np.ravel(dist))] = np.ravel(dist)[:5]
        k1, k2, p1, p2, k3 = d
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xy = np.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                       y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y], -1)
    return xy @ K[:2, :2].T + K[:2, 2]


def _bary_coefficients(p: np.ndarray, area2: np.ndarray) -> np.ndarray:
    """``(F, 2, 3)``: ``b_k(x, y) = c[k, 0] x + c[k, 1] y + c[k, 2]`` for ``k = 1, 2`` (``b_0 = 1 - b_1 - b_2``)
    of screen triangles ``p (F, 3, 2)`` with twice-signed areas ``area2 (F,)`` (non-zero)."""
    p0, p1, p2 = p[:, 0], p[:, 1], p[:, 2]
    a1 = (p2[:, 1] - p0[:, 1]) / area2
    b1 = -(p2[:, 0] - p0[:, 0]) / area2
    a2 = -(p1[:, 1] - p0[:, 1]) / area2
    b2 = (p1[:, 0] - p0[:, 0]) / area2
    c1 = -(a1 * p0[:, 0] + b1 * p0[:, 1])
    c2 = -(a2 * p0[:, 0] + b2 * p0[:, 1])
    return np.stack([np.stack([a1, b1, c1], -1), np.stack([a2, b2, c2], -1)], 1)


def _row_spans(coef: np.ndarray, x0, x1, y0, y1, W: int):
    """Scanline spans: for every row ``y`` of every triangle's box, the pixel columns whose centres can
    be inside (a margin of 1e-6 px; the exact test follows) and each barycentric coordinate along the
    row, ``b_k(x) = a_k x + c_k`` -> ``(tri, y, xs, count, a1, c1, a2, c2)``, each ``(R,)``, of the
    non-empty rows. ``coef (F, 2, 3)`` from :func:`_bary_coefficients`, boxes inclusive ``(F,)``."""
    ny = y1 - y0 + 1
    tri = np.repeat(np.arange(len(ny)), ny)
    y = y0[tri] + (np.arange(len(tri)) - np.repeat(np.cumsum(ny) - ny, ny))
    fy = y.astype(np.float64)
    a1, a2 = coef[tri, 0, 0], coef[tri, 1, 0]
    c1 = coef[tri, 0, 1] * fy + coef[tri, 0, 2]
    c2 = coef[tri, 1, 1] * fy + coef[tri, 1, 2]
    lo = np.full(len(tri), -np.inf)
    hi = np.full(len(tri), np.inf)
    ok = np.ones(len(tri), bool)
    for a, c in ((a1, c1), (a2, c2), (-a1 - a2, 1.0 - c1 - c2)):
        flat = np.abs(a) < 1e-15
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = (-EPS_BARY - c) / np.where(flat, 1.0, a)  # b_k(x) >= -eps  <=>  x >=/<= bound
        lo = np.where(~flat & (a > 0), np.maximum(lo, bound), lo)
        hi = np.where(~flat & (a < 0), np.minimum(hi, bound), hi)
        ok &= ~(flat & (c < -EPS_BARY))
    xs = np.maximum(np.ceil(np.maximum(lo, -1.0) - 1e-6), x0[tri])
    xe = np.minimum(np.floor(np.minimum(hi, W + 1.0) + 1e-6), x1[tri])
    count = np.where(ok, xe - xs + 1, 0).astype(np.int64)
    k = count > 0
    return tri[k], y[k], xs[k].astype(np.int64), count[k], a1[k], c1[k], a2[k], c2[k]


def _min3(a: np.ndarray) -> np.ndarray:
    return np.minimum(np.minimum(a[:, 0], a[:, 1]), a[:, 2])


def _max3(a: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])


def rasterize_screen(uv: np.ndarray, z: np.ndarray, size: tuple[int, int], chunk: int = 1 << 20,
                     face_ids: np.ndarray | None = None) -> Fragments:
    """Rasterize screen triangles with a z-buffer.

    ``uv (F, 3, 2)`` pixel coordinates of each triangle's corners (pixel centres at integers),
    ``z (F, 3)`` their camera depths (> 0), ``size (width, height)``. Both windings are drawn (cull
    before calling). The nearest fragment (smallest perspective-correct ``z``) wins per pixel,
    whatever the order of the triangles. ``face_ids (F,)``: the ids to store (default ``0..F-1``).
    -> :class:`Fragments` over the region the triangles touch.
    """
    W, H = int(size[0]), int(size[1])
    uv = np.asarray(uv, np.float64).reshape(-1, 3, 2)
    z = np.asarray(z, np.float64).reshape(-1, 3)
    if len(uv) == 0:
        return empty_fragments((W, H))
    area2 = ((uv[:, 1, 0] - uv[:, 0, 0]) * (uv[:, 2, 1] - uv[:, 0, 1])
             - (uv[:, 2, 0] - uv[:, 0, 0]) * (uv[:, 1, 1] - uv[:, 0, 1]))
    lo, hi = _min3(uv), _max3(uv)  # (F, 2); faster than reducing the middle axis
    x0 = np.maximum(np.ceil(lo[:, 0] - 1e-9), 0).astype(np.int64)
    y0 = np.maximum(np.ceil(lo[:, 1] - 1e-9), 0).astype(np.int64)
    x1 = np.minimum(np.floor(hi[:, 0] + 1e-9), W - 1).astype(np.int64)
    y1 = np.minimum(np.floor(hi[:, 1] + 1e-9), H - 1).astype(np.int64)
    keep = (x1 >= x0) & (y1 >= y0) & (np.abs(area2) > 1e-12) & np.isfinite(area2)
    if not keep.any():
        return empty_fragments((W, H))
    ids = np.flatnonzero(keep)
    labels = ids if face_ids is None else np.asarray(face_ids, np.int64)[ids]
    uv, z, area2, x0, x1, y0, y1 = uv[ids], z[ids], area2[ids], x0[ids], x1[ids], y0[ids], y1[ids]
    coef = _bary_coefficients(uv, area2)  # (F, 2, 3)
    iz = 1.0 / z  # (F, 3): 1/z is linear in screen space
    rx0, ry0 = int(x0.min()), int(y0.min())
    rw, rh = int(x1.max()) - rx0 + 1, int(y1.max()) - ry0 + 1
    best = np.zeros(rw * rh, np.float64)  # 1/z of the nearest fragment (0: nothing)
    face = np.full(rw * rh, -1, np.int64)

    tri, ry, rxs, n, a1, c1, a2, c2 = _row_spans(coef, x0, x1, y0, y1, W)
    # 1/z along a row: iz0 b0 + iz1 b1 + iz2 b2 = gx x + g0
    i0, i1, i2 = iz[tri, 0], iz[tri, 1], iz[tri, 2]
    gx = (i1 - i0) * a1 + (i2 - i0) * a2
    g0 = i0 + (i1 - i0) * c1 + (i2 - i0) * c2
    base = (ry - ry0) * rw - rx0  # pixel index of column 0 of the row, in the region
    ends = np.cumsum(n)
    start = 0
    while start < len(tri):  # groups of rows of about `chunk` candidates
        stop = int(np.searchsorted(ends, (ends[start - 1] if start else 0) + chunk, side="right"))
        stop = max(stop, start + 1)
        cnt = n[start:stop]
        first = np.cumsum(cnt) - cnt
        rr = start + np.repeat(np.arange(len(cnt)), cnt)  # the row of each candidate
        px = np.arange(int(cnt.sum())) + np.repeat(rxs[start:stop] - first, cnt)
        fx = px.astype(np.float64)
        b1 = a1[rr] * fx + c1[rr]
        b2 = a2[rr] * fx + c2[rr]
        inside = (b1 >= -EPS_BARY) & (b2 >= -EPS_BARY) & (1.0 - b1 - b2 >= -EPS_BARY)
        rr, fx = rr[inside], fx[inside]
        pix = base[rr] + px[inside]
        inv = gx[rr] * fx + g0[rr]
        np.maximum.at(best, pix, inv)
        win = inv >= best[pix]
        face[pix[win]] = tri[rr[win]]
        start = stop

    covered = np.flatnonzero(face >= 0)
    t = face[covered]
    fx = (covered % rw + rx0).astype(np.float64)
    fy = (covered // rw + ry0).astype(np.float64)
    c = coef[t]
    b1 = c[:, 0, 0] * fx + c[:, 0, 1] * fy + c[:, 0, 2]
    b2 = c[:, 1, 0] * fx + c[:, 1, 1] * fy + c[:, 1, 2]
    w = np.stack([iz[t, 0] * (1.0 - b1 - b2), iz[t, 1] * b1, iz[t, 2] * b2], -1)  # perspective-correct
    bary = np.zeros((rw * rh, 3), np.float32)
    bary[covered] = w / (w[:, 0] + w[:, 1] + w[:, 2])[:, None]
    depth = np.full(rw * rh, np.inf, np.float32)
    depth[covered] = 1.0 / best[covered]
    face_out = np.full(rw * rh, -1, np.int32)
    face_out[covered] = labels[t]
    return Fragments(rx0, ry0, depth.reshape(rh, rw), face_out.reshape(rh, rw), bary.reshape(rh, rw, 3), (W, H))


def rasterize(vertices_c: np.ndarray, faces: np.ndarray, K: np.ndarray, size: tuple[int, int],
              cull_back: bool = True, near: float = 1e-3, chunk: int = 1 << 20,
              dist: np.ndarray | None = None) -> Fragments:
    """Rasterize a mesh seen by a pinhole camera.

    ``vertices_c (V, 3)`` camera frame, ``faces (F, 3)`` int, ``K (3, 3)``, ``size (width, height)``;
    ``dist``: lens distortion applied to the vertices (:func:`project`; edges stay straight between
    them, which is close for small triangles).
    ``cull_back``: skip faces turned away from the camera. Faces with a vertex at ``z < near`` are
    skipped, as are faces entirely off the image. -> :class:`Fragments` (``face`` indexes ``faces``).
    """
    v = np.asarray(vertices_c, np.float64)
    f = np.asarray(faces, np.int64)
    uv = project(v, K, dist)[f]  # (F, 3, 2)
    z = v[:, 2][f]  # (F, 3)
    ok = (z[:, 0] >= near) & (z[:, 1] >= near) & (z[:, 2] >= near)
    if cull_back:
        area2 = ((uv[:, 1, 0] - uv[:, 0, 0]) * (uv[:, 2, 1] - uv[:, 0, 1])
                 - (uv[:, 2, 0] - uv[:, 0, 0]) * (uv[:, 1, 1] - uv[:, 0, 1]))
        ok &= area2 < 0  # clockwise on screen (y down): the outward side faces the camera
    W, H = int(size[0]), int(size[1])
    lo, hi = _min3(uv), _max3(uv)
    ok &= (hi[:, 0] >= -0.5) & (lo[:, 0] <= W - 0.5) & (hi[:, 1] >= -0.5) & (lo[:, 1] <= H - 0.5)
    ids = np.flatnonzero(ok)
    return rasterize_screen(uv[ids], z[ids], (W, H), chunk=chunk, face_ids=ids)


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit outward normals ``(F, 3)`` of ``vertices (V, 3)``, ``faces (F, 3)`` (``cross(v1 - v0, v2 - v0)``)."""
    v = np.asarray(vertices, np.float64)
    tri = v[np.asarray(faces, np.int64)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return n / (np.linalg.norm(n, axis=1, keepdims=True) + 1e-12)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit vertex normals ``(V, 3)``: the area-weighted mean of the adjacent faces' normals."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
    idx = f.T.ravel()  # (3F,): every face's corners, corner by corner
    rep = np.tile(n, (3, 1))
    out = np.stack([np.bincount(idx, rep[:, d], minlength=len(v)) for d in range(3)], -1)
    return out / (np.linalg.norm(out, axis=1, keepdims=True) + 1e-12)


def shade(frag: Fragments, vertices_c: np.ndarray, faces: np.ndarray, colors: Sequence[float] | np.ndarray,
          smooth: bool = True, ambient: float = 0.3, normals_c: np.ndarray | None = None) -> np.ndarray:
    """Lambert shading with a headlight (a light at the camera's centre) over the fragments' region.

    ``vertices_c (V, 3)`` camera frame and ``faces (F, 3)`` as rasterized; ``colors``: one RGB in
    [0, 1] ``(3,)`` or one per face ``(F, 3)``; ``smooth``: the intensity is computed per vertex (from
    the vertex normals, or ``normals_c (V, 3)``) and interpolated (Gouraud), else once per face
    (flat, at its centroid). Intensity ``ambient + (1 - ambient) * |n . d|`` with ``d`` the unit
    direction from the point to the camera (two-sided). -> ``(h, w, 3)`` float32 RGB in [0, 1] (0
    where nothing).
    """
    h, w = frag.face.shape
    out = np.zeros((h, w, 3), np.float32)
    m = frag.face >= 0
    if not m.any():
        return out
    v = np.asarray(vertices_c, np.float64)
    f = np.asarray(faces, np.int64)
    fid = frag.face[m]
    if smooth:
        nv = vertex_normals(v, f) if normals_c is None else np.asarray(normals_c, np.float64)
        d = v / (np.linalg.norm(v, axis=1, keepdims=True) + 1e-12)
        lam_v = ambient + (1.0 - ambient) * np.abs(np.einsum("vd,vd->v", nv, d))
        lam = np.einsum("mk,mk->m", frag.bary[m], lam_v[f[fid]].astype(np.float32))
    else:
        cen = v[f].mean(1)
        d = cen / (np.linalg.norm(cen, axis=1, keepdims=True) + 1e-12)
        lam_f = ambient + (1.0 - ambient) * np.abs(np.einsum("fd,fd->f", face_normals(v, f), d))
        lam = lam_f[fid]
    col = np.asarray(colors, np.float32)
    out[m] = (col[fid] if col.ndim == 2 else col) * lam[:, None].astype(np.float32)
    return out


def composite(image: np.ndarray, frag: Fragments, rgb: np.ndarray, opacity: float = 1.0, feather: bool = True,
              outline: float = 0.0, outline_rgb: Sequence[int] = (40, 40, 40)) -> np.ndarray:
    """``image (H, W, 3)`` uint8 with the shaded region ``rgb (h, w, 3)`` in [0, 1] blended in where the
    fragments cover, at ``opacity``; a new image. ``feather``: soften the silhouette by about a pixel
    (the coverage blurred with a small Gaussian, the colour carried outwards), a cheap anti-aliasing;
    ``outline``: darken the silhouette's boundary towards ``outline_rgb`` by this much (0..1)."""
    out = np.array(image, dtype=np.uint8, copy=True)
    if not frag.face.size:
        return out
    H, W = out.shape[:2]
    h, w = frag.face.shape
    pad = 1 if (feather or outline) else 0
    y0, x0 = max(frag.y0 - pad, 0), max(frag.x0 - pad, 0)
    y1, x1 = min(frag.y0 + h + pad, H), min(frag.x0 + w + pad, W)
    m = np.zeros((y1 - y0, x1 - x0), np.float32)
    c = np.zeros((y1 - y0, x1 - x0, 3), np.float32)
    sl = (slice(frag.y0 - y0, frag.y0 - y0 + h), slice(frag.x0 - x0, frag.x0 - x0 + w))
    m[sl] = frag.mask
    c[sl] = rgb
    a, col = m, c
    if feather:
        a = cv2.GaussianBlur(m, (3, 3), 0.6, borderType=cv2.BORDER_CONSTANT)
        spread = cv2.GaussianBlur(c * m[..., None], (3, 3), 0.6, borderType=cv2.BORDER_CONSTANT)
        col = np.where(m[..., None] > 0, c, spread / np.maximum(a, 1e-6)[..., None])
    if outline:
        edge = m - cv2.erode(m, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
        if feather:
            edge = cv2.GaussianBlur(edge, (3, 3), 0.6, borderType=cv2.BORDER_CONSTANT) * m
        k = (float(outline) * edge)[..., None]
        col = col * (1 - k) + np.asarray(outline_rgb, np.float32) / 255.0 * k
    region = out[y0:y1, x0:x1].astype(np.float32)
    alpha = (a * float(opacity))[..., None]
    out[y0:y1, x0:x1] = np.clip(region * (1.0 - alpha) + col * 255.0 * alpha + 0.5, 0, 255).astype(np.uint8)
    return out


def render_mesh_rgba(vertices_c: np.ndarray, faces: np.ndarray, K: np.ndarray, size: tuple[int, int],
                     colors: Sequence[float] | np.ndarray = (0.72, 0.75, 0.85), smooth: bool = True,
                     ambient: float = 0.3, cull_back: bool = True) -> tuple[Fragments, np.ndarray]:
    """Rasterize and shade in one call: -> ``(fragments, rgb (h, w, 3) float32)`` (see :func:`rasterize`,
    :func:`shade`); blend with :func:`composite`."""
    frag = rasterize(vertices_c, faces, K, size, cull_back=cull_back)
    return frag, shade(frag, vertices_c, faces, colors, smooth=smooth, ambient=ambient)
