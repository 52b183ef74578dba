"""Multi-view geometry primitives on normalized image coordinates (``fitting/mvg.py`` chains them).

Pixels to normalized, undistorted coordinates and back (:func:`normalize_pixels`,
:func:`to_pixels`), projection (:func:`project_normalized`), robust multi-view triangulation
(:func:`triangulate`), PnP-RANSAC (:func:`pnp`) and the two-view relative pose
(:func:`essential_pose`, :func:`sampson_distance`, :func:`parallax_deg`). Every random choice
(OpenCV's RANSAC) is seeded from a numpy ``rng`` (:func:`seed_opencv`).
"""

from __future__ import annotations

import cv2
import numpy as np


def normalize_pixels(kp2d: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
    """Pixels ``(C, T, K, 2)`` -> normalized undistorted coordinates ``(C, T, K, 2)``."""
    out = np.empty(kp2d.shape[:-1] + (2,), dtype=np.float64)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    for c in range(kp2d.shape[0]):
        uv = np.nan_to_num(kp2d[c, ..., :2].reshape(-1, 2).astype(np.float64))
        fx, s, cx, fy, cy = K[c, 0, 0], K[c, 0, 1], K[c, 0, 2], K[c, 1, 1], K[c, 1, 2]
        y = (uv[:, 1] - cy) / fy
        x = (uv[:, 0] - cx - s * y) / fx
        xy = np.stack([x, y], -1)
        if dist is not None and np.any(dist[c] != 0):
            xy = cv2.undistortPoints(xy[:, None], np.eye(3), np.asarray(dist[c], np.float64), criteria=crit)[:, 0]
        out[c] = xy.reshape(kp2d.shape[1:-1] + (2,))
    return out


def to_pixels(xy: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
    """Normalized undistorted ``(..., 2)`` -> raw pixels with one camera's ``K (3, 3)`` and ``dist (5,)``."""
    x, y = xy[..., 0], xy[..., 1]
    if dist is not None and np.any(dist != 0):
        k1, k2, p1, p2, k3 = (list(np.asarray(dist, np.float64)) + [0.0])[:5]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        x, y = (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)
    return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], -1)


def seed_opencv(rng: np.random.Generator) -> None:
    """Seed OpenCV's RANSAC from ``rng`` (draws one integer)."""
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))


def project_normalized(R: np.ndarray, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R (..., 3, 3)``, ``t (..., 3)``, ``X (..., 3)`` -> normalized ``(..., 2)``, depth ``(...)``."""
    Xc = np.einsum("...ij,...j->...i", R, X) + t
    z = Xc[..., 2]
    zc = np.where(np.abs(z) < 1e-9, 1e-9, z)
    return Xc[..., :2] / zc[..., None], z


# ---------------------------------------------------------------------------------------------
# triangulation

def triangulate(xn: np.ndarray, w: np.ndarray, use: np.ndarray, R: np.ndarray, t: np.ndarray, f: np.ndarray,
                gate_px: float, huber_px: float, gn_iters: int = 4, reject_rounds: int = 3
                ) -> tuple[np.ndarray, np.ndarray]:
    """Robust multi-view triangulation of every (frame, keypoint).

    ``xn (C, T, K, 2)`` normalized observations, ``w (C, T, K)`` weights (confidence), ``use (C, T, K)``
    usable views (confident and the camera placed in that frame), ``R (C, T, 3, 3)``, ``t (C, T, 3)``,
    ``f (C,)`` focal (pixels per normalized unit). Weighted DLT, then Huber-IRLS Gauss-Newton on the
    reprojection error; a view whose error exceeds ``gate_px`` is dropped (the worst one per round)
    and the point re-solved. A point needs two views, positive depths and all errors under the gate.
    Returns ``X (T, K, 3)`` (NaN where not triangulated) and the views used ``(C, T, K)``.
    """
    C, T, Kp = use.shape
    N = T * Kp
    x = xn.reshape(C, N, 2)
    ww = np.where(use, w, 0.0).reshape(C, N)
    used = use.reshape(C, N).copy()
    tidx = np.repeat(np.arange(T), Kp)
    Rv = np.nan_to_num(R[:, tidx])  # (C, N, 3, 3)
    tv = np.nan_to_num(t[:, tidx])  # (C, N, 3)
    fv = f[:, None]
    X = np.full((N, 3), np.nan)
    A0 = _dlt_rows(x, Rv, tv)
    for _ in range(reject_rounds + 1):
        wv = np.where(used, ww, 0.0)
        Xn = _weighted_dlt(A0, wv, used.sum(0) >= 2)
        for _ in range(gn_iters):
            Xn = _gauss_newton_step(Xn, x, Rv, tv, fv, wv, huber_px)
        if not _reject_worst_views(Xn, x, Rv, tv, fv, used, gate_px):
            break
    good = (used.sum(0) >= 2) & np.isfinite(Xn).all(-1)
    u, z = project_normalized(Rv, tv, Xn[None])
    e = np.where(used, np.linalg.norm((u - x) * fv[..., None], axis=-1), 0.0)
    good &= ~(used & ((e > gate_px) | (z <= 0))).any(0)
    X[good] = Xn[good]
    used &= good[None]
    return X.reshape(T, Kp, 3), used.reshape(C, T, Kp)


def _dlt_rows(x: np.ndarray, Rv: np.ndarray, tv: np.ndarray) -> np.ndarray:
    """DLT rows ``x P3 - P1, y P3 - P2`` of every view: ``x (C, N, 2)``, ``Rv (C, N, 3, 3)``,
    ``tv (C, N, 3)`` -> ``(N, 2C, 4)``."""
    P = np.concatenate([Rv, tv[..., None]], -1)  # (C, N, 3, 4)
    A0 = np.concatenate([x[..., 0:1] * P[..., 2, :] - P[..., 0, :], x[..., 1:2] * P[..., 2, :] - P[..., 1, :]], 0)
    return A0.transpose(1, 0, 2)


def _weighted_dlt(A0: np.ndarray, wv: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """Points ``(N, 3)`` from the DLT rows ``A0 (N, 2C, 4)`` weighted by ``wv (C, N)``; points not
    ``cand (N,)`` (fewer than two views) are solved on an identity system."""
    A = A0 * np.concatenate([wv, wv], 0).T[..., None]
    M = np.matmul(A.transpose(0, 2, 1), A)  # (N, 4, 4)
    M[~cand] = np.eye(4)
    _, vec = np.linalg.eigh(M)
    h = vec[:, :, 0]
    return h[:, :3] / np.where(np.abs(h[:, 3:]) < 1e-12, 1e-12, h[:, 3:])


def _gauss_newton_step(Xn: np.ndarray, x: np.ndarray, Rv: np.ndarray, tv: np.ndarray, fv: np.ndarray,
                       wv: np.ndarray, huber_px: float) -> np.ndarray:
    """One Gauss-Newton step with Huber weights on the pixel reprojection error of ``Xn (N, 3)``."""
    C, N = wv.shape
    Xc = (Rv * Xn[None, :, None, :]).sum(-1) + tv
    z = np.where(np.abs(Xc[..., 2]) < 1e-9, 1e-9, Xc[..., 2])
    u = Xc[..., :2] / z[..., None]
    r = (u - x) * fv[..., None]  # (C, N, 2) pixels
    e = np.sqrt((r * r).sum(-1))
    sq = np.sqrt(np.where(e > huber_px, huber_px / np.maximum(e, 1e-12), 1.0) * wv)[..., None]
    # d r / d X = f (R[:2] - u R[2]) / z, rows weighted by sqrt(Huber weight x confidence)
    J = (Rv[..., :2, :] - u[..., :, None] * Rv[..., 2:3, :]) * (fv / z)[..., None, None] * sq[..., None]
    Jt = J.transpose(1, 0, 2, 3).reshape(N, 2 * C, 3)
    rt = (r * sq).transpose(1, 0, 2).reshape(N, 2 * C, 1)
    H = np.matmul(Jt.transpose(0, 2, 1), Jt) + 1e-9 * np.eye(3)
    g = np.matmul(Jt.transpose(0, 2, 1), rt)
    return Xn - np.linalg.solve(H, g)[..., 0]


def _reject_worst_views(Xn: np.ndarray, x: np.ndarray, Rv: np.ndarray, tv: np.ndarray, fv: np.ndarray,
                        used: np.ndarray, gate_px: float) -> bool:
    """Drop, in place in ``used (C, N)``, the worst view of each point with a view over ``gate_px``
    or behind its camera (all views of a two-view point); False when no view was bad."""
    N = used.shape[1]
    u, z = project_normalized(Rv, tv, Xn[None])
    e = np.where(used, np.linalg.norm((u - x) * fv[..., None], axis=-1), 0.0)
    bad_view = used & ((e > gate_px) | (z <= 0))
    if not bad_view.any():
        return False
    worst = np.argmax(np.where(used, np.where(z <= 0, np.inf, e), -1.0), 0)
    drop = bad_view[worst, np.arange(N)] & (used.sum(0) > 2)
    used[worst[drop], np.nonzero(drop)[0]] = False
    used[:, bad_view.any(0) & ~drop] = False  # two views that disagree: no point
    return True


# ---------------------------------------------------------------------------------------------
# resection and two-view geometry

def pnp(obj: np.ndarray, img: np.ndarray, thr: float, rng: np.random.Generator, iters: int,
        min_inliers: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """PnP-RANSAC + LM refinement on the inliers, normalized image coordinates.

    ``obj (n, 3)``, ``img (n, 2)``; returns ``(R, t, inlier mask)`` or None (``rng`` is drawn from
    only when there are enough points to try)."""
    if len(obj) < max(min_inliers, 6):
        return None
    seed_opencv(rng)
    try:
        ok, rvec, tvec, inl = cv2.solvePnPRansac(obj.astype(np.float64), img.astype(np.float64), np.eye(3), None,
                                                 iterationsCount=iters, reprojectionError=thr, confidence=0.999,
                                                 flags=cv2.SOLVEPNP_AP3P)
    except cv2.error:
        return None
    if not ok or inl is None or len(inl) < min_inliers:
        return None
    idx = inl[:, 0]
    rvec, tvec = cv2.solvePnPRefineLM(obj[idx], img[idx], np.eye(3), None, rvec, tvec)
    R = cv2.Rodrigues(rvec)[0]
    t = tvec[:, 0]
    u, z = project_normalized(R, t, obj)
    inliers = (np.linalg.norm(u - img, axis=-1) < thr) & (z > 0)
    if inliers.sum() < min_inliers:
        return None
    return R, t, inliers


def sampson_distance(E: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Sampson distance ``(n,)`` of normalized correspondences ``x1, x2 (n, 2)`` to the epipolar geometry ``E``."""
    h1 = np.concatenate([x1, np.ones((len(x1), 1))], 1)
    h2 = np.concatenate([x2, np.ones((len(x2), 1))], 1)
    Ex1, Etx2 = h1 @ E.T, h2 @ E
    num = (h2 * Ex1).sum(-1) ** 2
    den = Ex1[:, 0] ** 2 + Ex1[:, 1] ** 2 + Etx2[:, 0] ** 2 + Etx2[:, 1] ** 2
    return np.sqrt(num / np.maximum(den, 1e-30))


def essential_pose(x1: np.ndarray, x2: np.ndarray, thr: float, rng: np.random.Generator
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Relative pose of camera 2 w.r.t. camera 1 (``x_2 = R x_1 + t``, ``|t| = 1``) and the inlier mask.

    Candidates from plain RANSAC and, where OpenCV has it, MAGSAC++ (plain RANSAC was seen to settle
    on a wrong essential matrix whose inliers then mostly fail the cheirality check, at 88 % true
    inliers); every candidate is scored the same way, by the correspondences within ``thr`` (Sampson
    distance) that also lie in front of both cameras, and the best is kept."""
    seed_opencv(rng)
    cands = []
    methods = [cv2.RANSAC] + ([cv2.USAC_MAGSAC] if hasattr(cv2, "USAC_MAGSAC") else [])
    for method in methods:
        E, mask = cv2.findEssentialMat(x1, x2, np.eye(3), method=method, prob=0.999, threshold=thr, maxIters=2000)
        if E is not None:
            cands += [E[i:i + 3] for i in range(0, E.shape[0] // 3 * 3, 3)]
    best = None
    for E in cands:
        inl = (sampson_distance(E, x1, x2) < thr).astype(np.uint8)[:, None]
        if inl.sum() < 8:
            continue
        n, R, t, m = cv2.recoverPose(E, x1, x2, np.eye(3), mask=inl)
        if best is None or n > best[0]:
            best = (n, R, t[:, 0], m[:, 0] > 0)
    if best is None or best[0] < 8:
        return None
    return best[1], best[2], best[3]


def parallax_deg(R: np.ndarray, t: np.ndarray, X: np.ndarray) -> float:
    """Median angle (deg) at the points ``X (n, 3)`` between the rays to camera 1 (origin) and camera 2."""
    c2 = -R.T @ t
    a, b = X, X - c2
    cos = (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) + 1e-12)
    return float(np.degrees(np.median(np.arccos(np.clip(cos, -1, 1))))) if len(X) else 0.0
