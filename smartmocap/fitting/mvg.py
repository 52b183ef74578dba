"""Multi-view geometry initializer: camera poses and 3D keypoints straight from 2D body keypoints.

:func:`relative_cameras` treats every confident (frame, keypoint) detection as a point
correspondence between cameras (a moving subject gives a rich, well spread point set) and runs
classical structure from motion on it, with known intrinsics:

1. **Normalize.** Pixels -> normalized, undistorted image coordinates (``K^-1`` with skew, then
   ``cv2.undistortPoints`` with the OpenCV ``(k1, k2, p1, p2, k3)`` model, iterated to convergence).
2. **Initial pair.** For the *reference* camera (the static camera with the largest summed
   confidence of its confident detections) and each other static camera: essential matrix with
   RANSAC and MAGSAC++ (``cv2.findEssentialMat`` on normalized coordinates; the candidate with the
   most cheirality-consistent Sampson inliers) and ``cv2.recoverPose``. The
   partners with the best ``inliers x min(1, parallax / 4 deg)`` scores are candidates (only if
   the reference pairs with nobody are all static pairs tried). The ``init_pairs`` best candidates
   are each grown through steps 3-4; the solution that places the most static cameras with the
   lowest median reprojection residual is kept (``info["initial_pairs_tried"]``). A wrong essential
   matrix can explain most of its own pair's points and still be the top candidate; it shows in
   the residuals of the other cameras.
3. **Grow.** Triangulate (weighted multi-view DLT, a few robust Gauss-Newton steps per point,
   worst-view rejection of outliers); then each further static camera by PnP-RANSAC
   (``cv2.solvePnPRansac`` + ``cv2.solvePnPRefineLM``) on the triangulated points, re-triangulating
   after each camera.
4. **Bundle adjustment** of the static camera poses and the points (``scipy.optimize.least_squares``,
   ``loss="soft_l1"``, ``f_scale`` in pixels, sparse Jacobian via ``jac_sparsity``; at most
   ``ba_max_points`` points, drawn with ``rng``, so its cost is bounded); then every point is
   re-triangulated with the refined cameras.
5. **Moving cameras.** Per frame, PnP-RANSAC against that frame's points triangulated by the
   static cameras; with several moving cameras, a second pass fills the frames still missing
   against points triangulated by every *other* placed camera (static and the other moving cameras'
   frames), which places frames that only one static camera sees. Then all frames of the camera are
   refined together (:func:`_smooth_track`): robust reprojection error plus small penalties on the
   second differences of its rotation (``smooth_rot``) and centre (``smooth_pos``), which removes
   the rotation/translation ambiguity of a small, distant body (single-frame PnP: ~2 deg even
   with exact 3D points; refined: ~0.3-0.5 deg on the synthetic rigs). ``smooth_rot = smooth_pos = 0``
   keeps the per-frame PnP poses.
   Frames without ``min_frame_points`` supporting points are not measured: their pose is
   **interpolated** over time from the measured frames (by the smoothness terms inside the span of
   measured frames, which is a slerp / linear centre when smoothing is off; held at the first /
   last measured pose before / after it). ``info["frame_ok"] (C, T)`` says which frames were
   measured; a moving camera with no measured frame is not ``ok`` (NaN poses).

The result is in the frame of the reference camera (its pose is the identity, zero translation),
up to one global scale (``info["scale"]`` says which):

- ``scale="body"`` (the default when ``keypoint_format`` is given): the median triangulated length
  of upper arms, forearms, thighs and shins equals nominal adult lengths (``NOMINAL_LIMB_M``), so
  the scene is roughly metric (to the subject's size, ~10 %);
- ``scale="baseline"`` (the default without a format, and the fallback when no limb can be
  measured): the reference camera's centre is at distance 1 from the centre of the other camera
  of the initial pair (``info["scale"]["pair"]``).

The vertical, the ground and the subject's own size are not this module's business (the fitter
fixes them with the body). Deterministic for a given ``rng``: every RANSAC call is seeded with
``cv2.setRNGSeed`` from it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation, Slerp

from smartmocap.io.formats import KeypointFormat, get_format

NOMINAL_LIMB_M: dict[tuple[str, str], float] = {
    ("left_shoulder", "left_elbow"): 0.29, ("right_shoulder", "right_elbow"): 0.29,
    ("left_elbow", "left_wrist"): 0.25, ("right_elbow", "right_wrist"): 0.25,
    ("left_hip", "left_knee"): 0.39, ("right_hip", "right_knee"): 0.39,
    ("left_knee", "left_ankle"): 0.41, ("right_knee", "right_ankle"): 0.41,
}
"""Nominal adult limb lengths (m) between keypoints, used by ``scale="body"`` (between SMPL's mean
body and the stand-in's; every supported keypoint format has these eight keypoints)."""


@dataclass
class MvgResult:
    """What :func:`relative_cameras` recovered (float64 numpy, reference-camera frame)."""

    R_w2c: np.ndarray
    """(C, T, 3, 3) world-to-camera rotations (NaN for cameras it could not place)."""
    t_w2c: np.ndarray
    """(C, T, 3) world-to-camera translations, ``x_c = R_w2c @ x_w + t_w2c`` (NaN likewise)."""
    points_w: np.ndarray
    """(T, K, 3) triangulated keypoints (NaN where not triangulated)."""
    ok: np.ndarray
    """(C,) bool: cameras it could place (a moving camera: in at least one frame)."""
    reprojection_px: np.ndarray
    """(C,) median pixel residual of the camera's confident detections of triangulated points
    (raw, distorted pixels; every frame with a pose, interpolated ones included); NaN if none."""
    info: dict = field(default_factory=dict)
    """``reference`` (camera index), ``initial_pair``, ``pairs`` (per tried static pair: shared
    detections, triangulated inliers, median parallax in degrees), ``pnp`` (per resected static
    camera: points, inliers), ``ba`` (points, observations, evaluations, median pixel residual before
    and after), ``moving`` (per moving camera: frames placed by PnP in each pass, ``track``
    refinement stats, frames ``measured``), ``frame_ok (C, T)`` (pose measured in that frame, not
    interpolated), ``scale`` (``mode``, ``factor`` applied, baseline ``pair``), ``triangulated``
    (number of points), ``seconds``."""


# ---------------------------------------------------------------------------------------------
# small helpers

def _normalize(kp2d: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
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


def _to_pixels(xy: np.ndarray, K: np.ndarray, dist: np.ndarray | None) -> np.ndarray:
    """Normalized undistorted ``(..., 2)`` -> raw pixels with one camera's ``K (3, 3)`` and ``dist (5,)``."""
    x, y = xy[..., 0], xy[..., 1]
    if dist is not None and np.any(dist != 0):
        k1, k2, p1, p2, k3 = (list(np.asarray(dist, np.float64)) + [0.0])[:5]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        x, y = (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)
    return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], -1)


def _seed(rng: np.random.Generator) -> None:
    cv2.setRNGSeed(int(rng.integers(0, 2**31 - 1)))


def _project_n(R: np.ndarray, t: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R (..., 3, 3)``, ``t (..., 3)``, ``X (..., 3)`` -> normalized ``(..., 2)``, depth ``(...)``."""
    Xc = np.einsum("...ij,...j->...i", R, X) + t
    z = Xc[..., 2]
    zc = np.where(np.abs(z) < 1e-9, 1e-9, z)
    return Xc[..., :2] / zc[..., None], z


def _triangulate(xn: np.ndarray, w: np.ndarray, use: np.ndarray, R: np.ndarray, t: np.ndarray, f: np.ndarray,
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
    P = np.concatenate([Rv, tv[..., None]], -1)  # (C, N, 3, 4)
    fv = f[:, None]
    X = np.full((N, 3), np.nan)
    # DLT rows x P3 - P1, y P3 - P2 of every view, (N, 2C, 4)
    A0 = np.concatenate([x[..., 0:1] * P[..., 2, :] - P[..., 0, :], x[..., 1:2] * P[..., 2, :] - P[..., 1, :]], 0)
    A0 = A0.transpose(1, 0, 2)
    for _ in range(reject_rounds + 1):
        wv = np.where(used, ww, 0.0)
        cand = used.sum(0) >= 2
        A = A0 * np.concatenate([wv, wv], 0).T[..., None]
        M = np.matmul(A.transpose(0, 2, 1), A)  # (N, 4, 4)
        M[~cand] = np.eye(4)
        _, vec = np.linalg.eigh(M)
        h = vec[:, :, 0]
        Xn = h[:, :3] / np.where(np.abs(h[:, 3:]) < 1e-12, 1e-12, h[:, 3:])
        # Gauss-Newton with Huber weights on the pixel reprojection error
        for _ in range(gn_iters):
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
            Xn = Xn - np.linalg.solve(H, g)[..., 0]
        u, z = _project_n(Rv, tv, Xn[None])
        e = np.where(used, np.linalg.norm((u - x) * fv[..., None], axis=-1), 0.0)
        bad_view = used & ((e > gate_px) | (z <= 0))
        if not bad_view.any():
            break
        worst = np.argmax(np.where(used, np.where(z <= 0, np.inf, e), -1.0), 0)
        drop = bad_view[worst, np.arange(N)] & (used.sum(0) > 2)
        used[worst[drop], np.nonzero(drop)[0]] = False
        used[:, bad_view.any(0) & ~drop] = False  # two views that disagree: no point
    good = (used.sum(0) >= 2) & np.isfinite(Xn).all(-1)
    u, z = _project_n(Rv, tv, Xn[None])
    e = np.where(used, np.linalg.norm((u - x) * fv[..., None], axis=-1), 0.0)
    good &= ~(used & ((e > gate_px) | (z <= 0))).any(0)
    X[good] = Xn[good]
    used &= good[None]
    return X.reshape(T, Kp, 3), used.reshape(C, T, Kp)


def _pnp(obj: np.ndarray, img: np.ndarray, thr: float, rng: np.random.Generator, iters: int,
         min_inliers: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """PnP-RANSAC + LM refinement on the inliers, normalized image coordinates.

    ``obj (n, 3)``, ``img (n, 2)``; returns ``(R, t, inlier mask)`` or None."""
    if len(obj) < max(min_inliers, 6):
        return None
    _seed(rng)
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
    u, z = _project_n(R, t, obj)
    inliers = (np.linalg.norm(u - img, axis=-1) < thr) & (z > 0)
    if inliers.sum() < min_inliers:
        return None
    return R, t, inliers


def _sampson(E: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Sampson distance ``(n,)`` of normalized correspondences ``x1, x2 (n, 2)`` to the epipolar geometry ``E``."""
    h1 = np.concatenate([x1, np.ones((len(x1), 1))], 1)
    h2 = np.concatenate([x2, np.ones((len(x2), 1))], 1)
    Ex1, Etx2 = h1 @ E.T, h2 @ E
    num = (h2 * Ex1).sum(-1) ** 2
    den = Ex1[:, 0] ** 2 + Ex1[:, 1] ** 2 + Etx2[:, 0] ** 2 + Etx2[:, 1] ** 2
    return np.sqrt(num / np.maximum(den, 1e-30))


def _essential(x1: np.ndarray, x2: np.ndarray, thr: float, rng: np.random.Generator
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Relative pose of camera 2 w.r.t. camera 1 (``x_2 = R x_1 + t``, ``|t| = 1``) and the inlier mask.

    Candidates from plain RANSAC and, where OpenCV has it, MAGSAC++ (plain RANSAC was seen to settle
    on a wrong essential matrix whose inliers then mostly fail the cheirality check, at 88 % true
    inliers); every candidate is scored the same way, by the correspondences within ``thr`` (Sampson
    distance) that also lie in front of both cameras, and the best is kept."""
    _seed(rng)
    cands = []
    methods = [cv2.RANSAC] + ([cv2.USAC_MAGSAC] if hasattr(cv2, "USAC_MAGSAC") else [])
    for method in methods:
        E, mask = cv2.findEssentialMat(x1, x2, np.eye(3), method=method, prob=0.999, threshold=thr, maxIters=2000)
        if E is not None:
            cands += [E[i:i + 3] for i in range(0, E.shape[0] // 3 * 3, 3)]
    best = None
    for E in cands:
        inl = (_sampson(E, x1, x2) < thr).astype(np.uint8)[:, None]
        if inl.sum() < 8:
            continue
        n, R, t, m = cv2.recoverPose(E, x1, x2, np.eye(3), mask=inl)
        if best is None or n > best[0]:
            best = (n, R, t[:, 0], m[:, 0] > 0)
    if best is None or best[0] < 8:
        return None
    return best[1], best[2], best[3]


def _parallax_deg(R: np.ndarray, t: np.ndarray, X: np.ndarray) -> float:
    """Median angle (deg) at the points ``X (n, 3)`` between the rays to camera 1 (origin) and camera 2."""
    c2 = -R.T @ t
    a, b = X, X - c2
    cos = (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) + 1e-12)
    return float(np.degrees(np.median(np.arccos(np.clip(cos, -1, 1))))) if len(X) else 0.0


def _bundle_adjust(cams: list[int], anchor: int, gauge: int, R: dict, t: dict, X: np.ndarray, obs_c: np.ndarray,
                   obs_p: np.ndarray, obs_x: np.ndarray, obs_w: np.ndarray, f: np.ndarray, f_scale: float,
                   max_nfev: int) -> tuple[dict, dict, np.ndarray, dict]:
    """Robust BA of static poses (all but ``anchor``) and points ``X (N, 3)``.

    Observations: camera ``obs_c (M,)``, point ``obs_p (M,)``, normalized ``obs_x (M, 2)``, weight
    ``obs_w (M,)``. Residuals in pixels; the scale gauge holds ``gauge``'s distance from ``anchor``."""
    free = [c for c in cams if c != anchor]
    slot = {c: i for i, c in enumerate(free)}
    nf, N, M = len(free), len(X), len(obs_c)
    rv0 = np.array([Rotation.from_matrix(R[c]).as_rotvec() for c in free]).reshape(nf, 3)
    tv0 = np.array([t[c] for c in free]).reshape(nf, 3)
    p0 = np.concatenate([rv0.ravel(), tv0.ravel(), X.ravel()])
    cam_slot = np.array([slot.get(c, -1) for c in obs_c])
    is_free = cam_slot >= 0
    fo = f[obs_c]
    d0 = float(np.linalg.norm(-R[gauge].T @ t[gauge]))
    gauge_w = 100.0 * float(np.median(f))

    def unpack(p):
        rv = p[:3 * nf].reshape(nf, 3)
        tv = p[3 * nf:6 * nf].reshape(nf, 3)
        return Rotation.from_rotvec(rv).as_matrix().reshape(nf, 3, 3), tv, p[6 * nf:].reshape(N, 3)

    Ra, ta = R[anchor], t[anchor]

    def fun(p):
        Rf, tf, P = unpack(p)
        Ro = np.where(is_free[:, None, None], Rf[np.maximum(cam_slot, 0)], Ra)
        to = np.where(is_free[:, None], tf[np.maximum(cam_slot, 0)], ta)
        u, _ = _project_n(Ro, to, P[obs_p])
        res = ((u - obs_x) * (fo * obs_w)[:, None]).ravel()
        gs = slot[gauge]
        cg = -Rf[gs].T @ tf[gs]
        return np.concatenate([res, [gauge_w * (np.linalg.norm(cg) - d0)]])

    rows, cols = [], []
    r_idx = np.arange(M)
    for a in range(2):
        rr = 2 * r_idx + a
        for k in range(3):
            rows.append(rr)
            cols.append(6 * nf + 3 * obs_p + k)
        for k in range(6):
            rows.append(rr[is_free])
            base = 3 * cam_slot[is_free] + (k if k < 3 else 3 * nf + (k - 3))
            cols.append(base)
    gs = slot[gauge]
    rows.append(np.full(6, 2 * M))
    cols.append(np.array([3 * gs, 3 * gs + 1, 3 * gs + 2, 3 * nf + 3 * gs, 3 * nf + 3 * gs + 1, 3 * nf + 3 * gs + 2]))
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    sparsity = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * M + 1, len(p0))).tocsr()
    sparsity.data[:] = 1
    r0 = fun(p0)
    sol = least_squares(fun, p0, jac_sparsity=sparsity, loss="soft_l1", f_scale=f_scale, method="trf",
                        x_scale="jac", max_nfev=max_nfev, xtol=1e-10, ftol=1e-8)
    Rf, tf, P = unpack(sol.x)
    R2, t2 = dict(R), dict(t)
    for c in free:
        R2[c], t2[c] = Rf[slot[c]], tf[slot[c]]
    e0 = np.linalg.norm(r0[:-1].reshape(-1, 2), axis=-1)
    e1 = np.linalg.norm(sol.fun[:-1].reshape(-1, 2), axis=-1)
    stats = {"points": int(N), "observations": int(M), "nfev": int(sol.nfev), "status": int(sol.status),
             "median_px_before": float(np.median(e0)), "median_px_after": float(np.median(e1))}
    return R2, t2, P, stats


def _skew(v: np.ndarray) -> np.ndarray:
    """``(..., 3) -> (..., 3, 3)`` cross-product matrices, ``skew(a) @ b = a x b``."""
    o = np.zeros(v.shape[:-1])
    return np.stack([np.stack([o, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], o, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], o], -1)], -2)


def _smooth_track(R0: np.ndarray, t0: np.ndarray, X: np.ndarray, x: np.ndarray, w: np.ndarray, obs: np.ndarray,
                  f: float, lam_rot: float, lam_pos: float, f_scale: float, max_iters: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Refine one moving camera's poses over a contiguous span of n frames, all frames at once.

    ``R0 (n, 3, 3)``, ``t0 (n, 3)`` initial poses; ``X (n, K, 3)`` points (held fixed), ``x (n, K, 2)``
    normalized observations, ``w (n, K)`` weights, ``obs (n, K)`` usable. Minimizes the robust (soft-L1
    per observation, scale ``f_scale`` pixels) reprojection error plus squared second differences of
    the rotation (``lam_rot``: in pixels of image shift, ``f * angle``) and of the camera centre
    (``lam_pos``: pixels of shift of a point at the median depth). Levenberg-Marquardt with an
    analytic block-banded Jacobian, left rotation increments, a sparse direct solve per step.
    Returns ``R (n, 3, 3)``, ``t (n, 3)``, the final pixel residual of each observation (``(n, K)``,
    NaN where not observed, inf behind the camera) and stats.
    """
    from scipy.sparse.linalg import spsolve

    n = len(R0)
    R = R0.copy()
    cc = -np.einsum("tji,tj->ti", R0, t0)
    ti, ki = np.nonzero(obs)
    Xo, xo, wo = X[ti, ki], x[ti, ki], w[ti, ki] * f
    M = len(ti)
    z0 = np.einsum("mj,mj->m", R[ti, 2], Xo - cc[ti])
    depth = float(np.median(z0[z0 > 0])) if (z0 > 0).any() else 1.0
    kr, kc = lam_rot * f, lam_pos * f / depth
    nj = max(n - 2, 0)

    def evaluate(R, cc):
        Y = np.einsum("mij,mj->mi", R[ti], Xo - cc[ti])
        z = Y[:, 2]
        front = z > 1e-9
        zc = np.where(front, z, 1e-9)
        u = Y[:, :2] / zc[:, None]
        r = (u - xo) * wo[:, None]
        r[~front] = 0.0
        Q = R[1:] @ np.swapaxes(R[:-1], -1, -2)
        vel = Rotation.from_matrix(Q).as_rotvec() if n >= 2 else np.zeros((0, 3))
        ar = (vel[1:] - vel[:-1]) * kr
        ac = (cc[2:] - 2 * cc[1:-1] + cc[:-2]) * kc
        s2 = (r ** 2).sum(-1)
        cost = float((2 * f_scale ** 2 * (np.sqrt(1 + s2 / f_scale ** 2) - 1)).sum() + (ar ** 2).sum() + (ac ** 2).sum())
        return cost, (Y, zc, u, r, s2, front, Q, ar, ac)

    # sparsity pattern (fixed): reprojection rows 2M x 6 columns, smoothing rows 3 x 9 each
    rr, cl = [], []
    rows_rep = np.arange(2 * M).reshape(M, 2)
    for a in range(2):
        for k in range(3):
            rr += [rows_rep[:, a], rows_rep[:, a]]
            cl += [3 * ti + k, 3 * n + 3 * ti + k]
    j = np.arange(nj)
    for block in range(2):
        off = 2 * M + block * 3 * nj
        for d in range(3):
            for a in range(3):
                for k in range(3):
                    rr.append(off + 3 * j + a)
                    cl.append(block * 3 * n + 3 * (j + d) + k)
    rr, cl = np.concatenate(rr), np.concatenate(cl)
    n_rows = 2 * M + 6 * nj
    eye = np.broadcast_to(np.eye(3), (nj, 3, 3))

    cost, st = evaluate(R, cc)
    cost0, lam, steps = cost, 1e-3, 0
    for _ in range(max_iters):
        Y, zc, u, r, s2, front, Q, ar, ac = st
        Ju = np.zeros((M, 2, 3))
        Ju[:, 0, 0] = Ju[:, 1, 1] = 1 / zc
        Ju[:, 0, 2] = -u[:, 0] / zc
        Ju[:, 1, 2] = -u[:, 1] / zc
        Ju *= (wo * front)[:, None, None]
        J_d = Ju @ -_skew(Y)   # d r / d delta (left increment of R)
        J_c = Ju @ -R[ti]      # d r / d centre
        vals = []
        for a in range(2):
            for k in range(3):
                vals += [J_d[:, a, k], J_c[:, a, k]]
        # rotation acceleration ar_j = log(Q_{j+1}) - log(Q_j): d/d delta_j ~ Q_j, delta_{j+1} ~ -(Q_{j+1} + I), delta_{j+2} ~ I
        Dr = [Q[:-1] * kr, -(Q[1:] + eye) * kr, eye * kr] if nj else []
        Dc = [eye * kc, -2 * eye * kc, eye * kc] if nj else []
        for D in (Dr, Dc):
            for d in range(3 if nj else 0):
                for a in range(3):
                    for k in range(3):
                        vals.append(D[d][:, a, k])
        J = coo_matrix((np.concatenate(vals), (rr, cl)), shape=(n_rows, 6 * n)).tocsr()
        wr = np.concatenate([np.repeat(1 / np.sqrt(1 + s2 / f_scale ** 2), 2), np.ones(6 * nj)])  # IRLS (soft-L1)
        res = np.concatenate([r.ravel(), ar.ravel(), ac.ravel()])
        Jw = J.multiply(wr[:, None]).tocsr()
        H = (J.T @ Jw).tocsc()
        g = J.T @ (wr * res)
        diag = H.diagonal()
        improved = False
        for _ in range(8):
            A = H + coo_matrix((lam * diag + 1e-9, (np.arange(6 * n), np.arange(6 * n))), shape=H.shape).tocsc()
            dp = -spsolve(A, g)
            Rn = Rotation.from_rotvec(dp[:3 * n].reshape(n, 3)).as_matrix() @ R
            cn = cc + dp[3 * n:].reshape(n, 3)
            cost_n, st_n = evaluate(Rn, cn)
            if cost_n < cost:
                improved = True
                break
            lam *= 10
        if not improved:
            break
        rel = (cost - cost_n) / max(cost, 1e-12)
        R, cc, cost, st = Rn, cn, cost_n, st_n
        steps += 1
        lam = max(lam / 10, 1e-7)
        if rel < 1e-7:
            break
    t = -np.einsum("tij,tj->ti", R, cc)
    Y, zc, u, r, s2, front = st[:6]
    err = np.full(obs.shape, np.nan)
    err[ti, ki] = np.where(front, np.linalg.norm(u - xo, axis=-1) * f, np.inf)
    return R, t, err, {"steps": steps, "cost_before": cost0, "cost_after": cost}


def structure_spread(points_w: np.ndarray) -> np.ndarray:
    """Principal standard deviations ``(3,)``, largest first, of the finite points of ``points_w
    (T, K, 3)`` pooled over frames and keypoints (NaN where fewer than 4 points): how much 3D
    structure the relative poses were solved from. A person walking spreads ~0.5 m or more along
    the second axis; one moving in place ~0.1 m (a thin vertical stick), where the relative
    rotations are poorly determined."""
    P = points_w[np.isfinite(points_w).all(-1)]
    if len(P) < 4:
        return np.full(3, np.nan)
    return np.linalg.svd(P - P.mean(0), compute_uv=False) / np.sqrt(len(P))


def _limb_scale(points: np.ndarray, fmt: KeypointFormat) -> float | None:
    """Factor that brings the median limb lengths of ``points (T, K, 3)`` to ``NOMINAL_LIMB_M``."""
    ratios = []
    for (a, b), nominal in NOMINAL_LIMB_M.items():
        if a in fmt.names and b in fmt.names:
            d = np.linalg.norm(points[:, fmt.index(a)] - points[:, fmt.index(b)], axis=-1)
            d = d[np.isfinite(d) & (d > 0)]
            if len(d) >= 3:
                ratios.append(nominal / float(np.median(d)))
    return float(np.median(ratios)) if ratios else None


def _interpolate_poses(R: np.ndarray, t: np.ndarray, measured: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fill unmeasured frames of one camera (``R (T, 3, 3)``, ``t (T, 3)``, ``measured (T,)``)."""
    T = len(measured)
    idx = np.nonzero(measured)[0]
    if len(idx) == 0:
        return np.full_like(R, np.nan), np.full_like(t, np.nan)
    if len(idx) == T:
        return R, t
    centres = -np.einsum("tji,tj->ti", R[idx], t[idx])
    times = np.clip(np.arange(T), idx[0], idx[-1]).astype(np.float64)
    if len(idx) == 1:
        Ri = np.repeat(R[idx], T, 0)
    else:
        Ri = Slerp(idx.astype(np.float64), Rotation.from_matrix(R[idx]))(times).as_matrix()
    ci = np.stack([np.interp(times, idx, centres[:, k]) for k in range(3)], -1)
    Ri[idx], ci[idx] = R[idx], centres
    return Ri, -np.einsum("tij,tj->ti", Ri, ci)


# ---------------------------------------------------------------------------------------------
def relative_cameras(kp2d: np.ndarray, K: np.ndarray, dist: np.ndarray | None, moving: np.ndarray,
                     min_conf: float = 0.3, rng: np.random.Generator | None = None, *,
                     keypoint_format: KeypointFormat | str | None = None, scale: str | None = None,
                     ransac_px: float = 4.0, gate_px: float = 15.0, f_scale_px: float = 2.0,
                     min_pair_points: int = 30, min_frame_points: int = 6, ba_max_points: int = 1500,
                     ba_max_nfev: int = 60, smooth_rot: float = 0.5, smooth_pos: float = 5.0,
                     track_max_iters: int = 30, init_pairs: int = 3) -> MvgResult:
    """Camera poses (static and per-frame moving) and 3D keypoints from 2D keypoints (module docstring).

    ``kp2d (C, T, K, 3)`` pixels + confidence (raw, distorted image), ``K (C, 3, 3)``, ``dist (C, 5) | None``,
    ``moving (C,)`` bool; detections with confidence ``>= min_conf`` (and finite) are used. ``rng`` seeds
    every random choice (default ``default_rng(0)``). ``keypoint_format`` (a format or its name) enables
    ``scale="body"``; ``scale`` is ``"body"`` or ``"baseline"`` (default: body when a format is given).
    ``ransac_px``: RANSAC thresholds (pixels); ``gate_px``: largest residual of a view kept in a
    triangulation; ``f_scale_px``: soft-L1 scale of the bundle adjustment. ``init_pairs``: how many of the
    best-scoring initial camera pairs are each grown into a full static solution; the one that places
    the most cameras with the lowest median reprojection residual is kept (a wrong essential matrix
    can score well on its own pair and still leave every other camera with a poor fit).

    Raises ValueError for fewer than two static cameras, bad shapes, or when no static pair has
    ``min_pair_points`` shared confident detections with a consistent essential matrix.
    """
    t_start = time.perf_counter()
    rng = np.random.default_rng(0) if rng is None else rng
    kp2d = np.asarray(kp2d, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    moving = np.asarray(moving, dtype=bool)
    if kp2d.ndim != 4 or kp2d.shape[-1] != 3:
        raise ValueError(f"kp2d must be (C, T, K, 3), got {kp2d.shape}")
    C, T, Kp, _ = kp2d.shape
    if K.shape != (C, 3, 3) or moving.shape != (C,):
        raise ValueError(f"K must be (C={C}, 3, 3) and moving (C,), got {K.shape} and {moving.shape}")
    if dist is not None:
        dist = np.asarray(dist, dtype=np.float64)
        if dist.ndim != 2 or dist.shape[0] != C or dist.shape[1] not in (4, 5):
            raise ValueError(f"dist must be (C={C}, 5), got {dist.shape}")
        dist = np.concatenate([dist, np.zeros((C, 5 - dist.shape[1]))], 1)
    static = [c for c in range(C) if not moving[c]]
    if len(static) < 2:
        raise ValueError(f"needs two or more static cameras for multi-view geometry; got {len(static)} "
                         f"(moving={moving.tolist()})")
    fmt = get_format(keypoint_format) if isinstance(keypoint_format, str) else keypoint_format
    scale = scale or ("body" if fmt is not None else "baseline")
    if scale not in ("body", "baseline"):
        raise ValueError(f"scale must be 'body' or 'baseline', got {scale!r}")
    if scale == "body" and fmt is None:
        raise ValueError("scale='body' needs keypoint_format")

    conf = np.nan_to_num(kp2d[..., 2])
    valid = np.isfinite(kp2d[..., :2]).all(-1) & (conf >= min_conf) & (conf > 0)
    xn = _normalize(kp2d, K, dist)
    f = 0.5 * (K[:, 0, 0] + K[:, 1, 1])
    thr = ransac_px / f  # normalized RANSAC thresholds per camera
    info: dict = {"pairs": [], "pnp": {}, "moving": {}}

    # --- initial pair: the reference and its best partner --------------------------------
    ref = max(static, key=lambda c: (float(conf[c][valid[c]].sum()), -c))
    info["reference"] = int(ref)

    def try_pair(i: int, j: int) -> tuple[float, np.ndarray, np.ndarray] | None:
        m = valid[i] & valid[j]
        rec = {"cams": (int(i), int(j)), "shared": int(m.sum()), "inliers": 0, "parallax_deg": 0.0}
        info["pairs"].append(rec)
        if m.sum() < min_pair_points:
            return None
        e = _essential(xn[i][m], xn[j][m], float(np.sqrt(thr[i] * thr[j])), rng)
        if e is None:
            return None
        R, tt, inl = e
        use = np.zeros((2,) + m.shape, bool)
        use[0][m], use[1][m] = inl, inl
        Rp = np.stack([np.broadcast_to(np.eye(3), (T, 3, 3)), np.broadcast_to(R, (T, 3, 3))])
        tp = np.stack([np.zeros((T, 3)), np.broadcast_to(tt, (T, 3))])
        X, _ = _triangulate(xn[[i, j]], conf[[i, j]], use, Rp, tp, f[[i, j]], gate_px, 2 * f_scale_px)
        good = np.isfinite(X).all(-1)
        rec["inliers"] = int(good.sum())
        rec["parallax_deg"] = _parallax_deg(R, tt, X[good])
        if good.sum() < min_pair_points:
            return None
        return good.sum() * min(1.0, rec["parallax_deg"] / 4.0), R, tt

    scored = []
    for i, j in [(ref, j) for j in static if j != ref]:
        r = try_pair(i, j)
        if r is not None:
            scored.append((r[0], i, j, r[1], r[2]))
    if not scored:
        for a, i in enumerate(static):
            for j in static[a + 1:]:
                if ref in (i, j):
                    continue
                r = try_pair(i, j)
                if r is not None:
                    scored.append((r[0], i, j, r[1], r[2]))
    if not scored:
        raise ValueError("no pair of static cameras shares enough confident keypoints with a consistent "
                         f"essential matrix (needs >= {min_pair_points} shared detections)")
    scored.sort(key=lambda r: -r[0])

    def stack(placed: dict, tset: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        Rall = np.full((C, T, 3, 3), np.nan)
        tall = np.full((C, T, 3), np.nan)
        for c in placed:
            Rall[c], tall[c] = placed[c], tset[c]
        have = np.isfinite(tall).all(-1)
        return Rall, tall, have

    def triangulate(Rs: dict, ts: dict) -> tuple[np.ndarray, np.ndarray]:
        Rall, tall, have = stack(Rs, ts)
        return _triangulate(xn, conf, valid & have[..., None], Rall, tall, f, gate_px, 2 * f_scale_px)

    def solve_static(anchor: int, partner: int, R12: np.ndarray, t12: np.ndarray) -> dict:
        """Static cameras grown from one initial pair by PnP, then bundle-adjusted; with their
        median reprojection residual (pixels, undistorted) as the score."""
        Rs: dict[int, np.ndarray] = {anchor: np.eye(3), partner: R12}
        ts: dict[int, np.ndarray] = {anchor: np.zeros(3), partner: np.asarray(t12, np.float64)}
        pnp: dict = {}
        X, used = triangulate(Rs, ts)
        pending = [c for c in static if c not in Rs]
        failed: set[int] = set()
        while pending:
            have_pt = np.isfinite(X).all(-1)
            counts = {c: int((valid[c] & have_pt).sum()) for c in pending}
            c = max(pending, key=lambda c: (counts[c], -c))
            m = valid[c] & have_pt
            res = _pnp(X[m], xn[c][m], float(thr[c]), rng, 500, max(12, min_frame_points))
            pnp[int(c)] = {"points": counts[c], "inliers": 0 if res is None else int(res[2].sum())}
            pending.remove(c)
            if res is None:
                failed.add(c)
                continue
            Rs[c], ts[c] = res[0], res[1]
            X, used = triangulate(Rs, ts)
            pending += sorted(failed)  # more points now: retry earlier failures
            failed.clear()
        ba: dict = {}
        if len(Rs) >= 2:
            have_pt = np.isfinite(X).all(-1).ravel()
            pts = np.nonzero(have_pt)[0]
            if len(pts) > ba_max_points:
                pts = np.sort(rng.choice(pts, ba_max_points, replace=False))
            cams = sorted(Rs)
            U = used.reshape(C, -1)[:, pts]  # (C, n)
            oc, op = np.nonzero(U)
            n_id = pts[op]
            ox = xn.reshape(C, -1, 2)[oc, n_id]
            ow = conf.reshape(C, -1)[oc, n_id]
            Rs, ts, _, ba = _bundle_adjust(cams, anchor, partner, Rs, ts, X.reshape(-1, 3)[pts], oc, op, ox, ow,
                                           f, f_scale_px, ba_max_nfev)
            X, used = triangulate(Rs, ts)
        # score: median residual over every static observation (unplaced cameras count as gated out)
        errs = []
        have_pt = np.isfinite(X).all(-1)
        for c in static:
            m = valid[c] & have_pt
            if c not in Rs:
                errs.append(np.full(int(m.sum()), gate_px))
                continue
            Y = X[m] @ Rs[c].T + ts[c]
            u = Y[:, :2] / np.maximum(Y[:, 2:], 1e-9)
            errs.append(np.linalg.norm(u - xn[c][m], axis=-1) * f[c])
        e = np.concatenate(errs) if errs else np.zeros(0)
        score = float(np.median(e)) if len(e) else float("inf")
        return {"anchor": anchor, "partner": partner, "Rs": Rs, "ts": ts, "X": X, "used": used, "pnp": pnp,
                "ba": ba, "median_px": score, "placed": len(Rs)}

    trials = []
    for _, i, j, R12, t12 in scored[:max(1, init_pairs)]:
        trials.append(solve_static(i, j, R12, t12))
    info["initial_pairs_tried"] = [{"pair": (int(r["anchor"]), int(r["partner"])), "placed": r["placed"],
                                    "median_px": r["median_px"]} for r in trials]
    best = min(trials, key=lambda r: (-r["placed"], r["median_px"]))
    anchor, partner, Rs, ts, X, used = (best[k] for k in ("anchor", "partner", "Rs", "ts", "X", "used"))
    info["initial_pair"] = (int(anchor), int(partner))
    info["pnp"], info["ba"] = best["pnp"], best["ba"]

    # --- moving cameras: per-frame PnP ----------------------------------------------------------
    Rall, tall, _ = stack(Rs, ts)
    frame_ok = np.zeros((C, T), bool)
    frame_ok[list(Rs)] = True
    mov = [c for c in range(C) if moving[c]]

    def place_moving(c: int, Xp: np.ndarray, frames: np.ndarray) -> int:
        n = 0
        for tt in np.nonzero(frames)[0]:
            m = valid[c, tt] & np.isfinite(Xp[tt]).all(-1)
            res = _pnp(Xp[tt][m], xn[c, tt][m], float(thr[c]), rng, 100, min_frame_points)
            if res is None:
                continue
            Rall[c, tt], tall[c, tt] = res[0], res[1]
            frame_ok[c, tt] = True
            n += 1
        return n

    for c in mov:
        info["moving"][int(c)] = {"pass1": place_moving(c, X, np.ones(T, bool))}
    for c in mov:
        X_o = X
        if len(mov) > 1:
            # points from every other placed camera (static + the other moving cameras' measured frames)
            others = frame_ok.copy()
            others[c] = False
            X_o, _ = _triangulate(xn, conf, valid & others[..., None], Rall, tall, f, gate_px, 2 * f_scale_px)
            info["moving"][int(c)]["pass2"] = place_moving(c, X_o, ~frame_ok[c])
        measured = frame_ok[c].copy()
        Rall[c], tall[c] = _interpolate_poses(Rall[c], tall[c], measured)
        idx = np.nonzero(measured)[0]
        if len(idx) and (smooth_rot > 0 or smooth_pos > 0):
            a, b = idx[0], idx[-1] + 1
            obs = valid[c, a:b] & np.isfinite(X_o[a:b]).all(-1)
            Rn, tn, err, info["moving"][int(c)]["track"] = _smooth_track(
                Rall[c, a:b], tall[c, a:b], X_o[a:b], xn[c, a:b], conf[c, a:b], obs, float(f[c]), smooth_rot, smooth_pos,
                f_scale_px, track_max_iters)
            Rall[c, a:b], tall[c, a:b] = Rn, tn
            frame_ok[c] = False
            frame_ok[c, a:b] = (np.nan_to_num(err, nan=np.inf) < gate_px).sum(-1) >= min_frame_points
            Rall[c, :a], tall[c, :a] = Rn[0], tn[0]
            Rall[c, b:], tall[c, b:] = Rn[-1], tn[-1]
        info["moving"][int(c)]["measured"] = int(frame_ok[c].sum())
    if mov:
        X, used = _triangulate(xn, conf, valid & frame_ok[..., None], Rall, tall, f, gate_px, 2 * f_scale_px)

    # --- into the reference camera's frame, then the scale ---------------------------------------
    if ref not in Rs:
        placed_static = [c for c in static if c in Rs]
        ref = max(placed_static, key=lambda c: (float(conf[c][valid[c]].sum()), -c))
        info["reference"] = int(ref)
    Rr, tr = Rs[ref], ts[ref]
    Rall = Rall @ Rr.T
    tall = tall - np.einsum("ctij,j->cti", Rall, tr)
    X = X @ Rr.T + tr
    s = None
    if scale == "body":
        s = _limb_scale(X, fmt)
        if s is None:
            scale = "baseline"
    if s is None:
        cp = -Rall[partner, 0].T @ tall[partner, 0] if partner != ref else -Rall[anchor, 0].T @ tall[anchor, 0]
        s = 1.0 / max(float(np.linalg.norm(cp)), 1e-12)
    tall, X = tall * s, X * s
    Rall[ref], tall[ref] = np.eye(3), 0.0
    info["scale"] = {"mode": scale, "factor": float(s),
                     "pair": (int(ref), int(partner if partner != ref else anchor)) if scale == "baseline" else None}

    # --- residuals -----------------------------------------------------------------------------
    ok = np.isfinite(tall).all(-1).any(-1)
    reproj = np.full(C, np.nan)
    for c in range(C):
        m = valid[c] & np.isfinite(X).all(-1) & np.isfinite(tall[c]).all(-1)[:, None]
        if not m.any():
            continue
        tt_idx, k_idx = np.nonzero(m)
        u, _ = _project_n(Rall[c, tt_idx], tall[c, tt_idx], X[tt_idx, k_idx])
        px = _to_pixels(u, K[c], None if dist is None else dist[c])
        reproj[c] = float(np.median(np.linalg.norm(px - kp2d[c, tt_idx, k_idx, :2], axis=-1)))
    info["frame_ok"] = frame_ok & ok[:, None]
    info["triangulated"] = int(np.isfinite(X).all(-1).sum())
    info["seconds"] = time.perf_counter() - t_start
    return MvgResult(R_w2c=Rall, t_w2c=tall, points_w=X, ok=ok, reprojection_px=reproj, info=info)
