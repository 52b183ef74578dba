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
   refined together (``mvg_track.smooth_track``): robust reprojection error plus small penalties on the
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

The knobs named above are the fields of ``fitting/config.py`` ``MvgConfig`` (the fit config's
``init.mvg``). This module chains the steps (``_detections``, ``_candidate_pairs``,
``_solve_static``: ``_resect_static`` + ``_adjust_static``, ``_register_moving``, ``_scale_factor``,
``_reprojection_px``); the primitives are ``mvg_solvers.py`` (normalization, triangulation, PnP,
essential matrix), ``mvg_bundle.py`` (bundle adjustment) and ``mvg_track.py`` (a moving camera's
interpolation and refinement).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from smartmocap.fitting.config import MvgConfig
from smartmocap.fitting.mvg_bundle import bundle_adjust
from smartmocap.fitting.mvg_solvers import essential_pose, normalize_pixels, parallax_deg, pnp, project_normalized, to_pixels, triangulate
from smartmocap.fitting.mvg_track import interpolate_poses, smooth_track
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


@dataclass(frozen=True)
class _Detections:
    """The checked inputs of :func:`relative_cameras` and the correspondences made of them."""

    kp2d: np.ndarray
    """(C, T, K, 3) pixels + confidence, float64."""
    K: np.ndarray
    """(C, 3, 3) intrinsics."""
    dist: np.ndarray | None
    """(C, 5) OpenCV distortion, or None."""
    moving: np.ndarray
    """(C,) bool."""
    static: list[int]
    """The static cameras, in order."""
    conf: np.ndarray
    """(C, T, K) confidence (0 where NaN)."""
    valid: np.ndarray
    """(C, T, K) usable detections (finite, confidence ``>= min_conf`` and positive)."""
    xn: np.ndarray
    """(C, T, K, 2) normalized undistorted coordinates."""
    f: np.ndarray
    """(C,) focal (pixels per normalized unit, mean of fx and fy)."""
    thr: np.ndarray
    """(C,) RANSAC thresholds in normalized units."""


@dataclass
class _StaticSolution:
    """The static cameras grown from one initial pair (:func:`_solve_static`)."""

    anchor: int
    """The initial pair's first camera (identity pose)."""
    partner: int
    """The initial pair's second camera (its distance from the anchor is the bundle adjustment's gauge)."""
    Rs: dict[int, np.ndarray]
    """``{camera: R_w2c (3, 3)}`` of the placed static cameras (the anchor's frame)."""
    ts: dict[int, np.ndarray]
    """``{camera: t_w2c (3,)}``."""
    X: np.ndarray
    """(T, K, 3) points triangulated by them."""
    used: np.ndarray
    """(C, T, K) the views of each point."""
    pnp: dict
    """Per resected camera: points, inliers."""
    ba: dict
    """Bundle-adjustment stats."""
    median_px: float
    """Median residual (pixels) over every static observation, unplaced cameras at ``gate_px``."""

    @property
    def placed(self) -> int:
        """How many static cameras it placed."""
        return len(self.Rs)


# ---------------------------------------------------------------------------------------------
# checks

def _check_inputs(kp2d, K, dist, moving) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray, list[int]]:
    """float64 / bool arrays (``dist`` padded to 5 coefficients) and the static cameras; ValueError
    for bad shapes or fewer than two static cameras."""
    kp2d = np.asarray(kp2d, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    moving = np.asarray(moving, dtype=bool)
    if kp2d.ndim != 4 or kp2d.shape[-1] != 3:
        raise ValueError(f"kp2d must be (C, T, K, 3), got {kp2d.shape}")
    C = kp2d.shape[0]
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
    return kp2d, K, dist, moving, static


def _scale_mode(scale: str | None, keypoint_format: KeypointFormat | str | None) -> tuple[str, KeypointFormat | None]:
    """``(scale mode, format)``: ``body`` by default when a format is given, else ``baseline``."""
    fmt = get_format(keypoint_format) if isinstance(keypoint_format, str) else keypoint_format
    scale = scale or ("body" if fmt is not None else "baseline")
    if scale not in ("body", "baseline"):
        raise ValueError(f"scale must be 'body' or 'baseline', got {scale!r}")
    if scale == "body" and fmt is None:
        raise ValueError("scale='body' needs keypoint_format")
    return scale, fmt


def _detections(kp2d: np.ndarray, K: np.ndarray, dist: np.ndarray | None, moving: np.ndarray, static: list[int],
                opts: MvgConfig) -> _Detections:
    """Step 1: the usable detections, normalized."""
    conf = np.nan_to_num(kp2d[..., 2])
    valid = np.isfinite(kp2d[..., :2]).all(-1) & (conf >= opts.min_conf) & (conf > 0)
    xn = normalize_pixels(kp2d, K, dist)
    f = 0.5 * (K[:, 0, 0] + K[:, 1, 1])
    thr = opts.ransac_px / f  # normalized RANSAC thresholds per camera
    return _Detections(kp2d=kp2d, K=K, dist=dist, moving=moving, static=static, conf=conf, valid=valid, xn=xn, f=f,
                       thr=thr)


def _most_confident(d: _Detections, cams: list[int]) -> int:
    """The camera of ``cams`` with the largest summed confidence of its usable detections (the lowest
    index on a tie)."""
    return -max((float(d.conf[c][d.valid[c]].sum()), -c) for c in cams)[1]


# ---------------------------------------------------------------------------------------------
# step 2: initial pair

def _score_pair(d: _Detections, i: int, j: int, opts: MvgConfig, rng: np.random.Generator, records: list
                ) -> tuple[float, np.ndarray, np.ndarray] | None:
    """Essential matrix of cameras ``i``, ``j`` and its score ``inliers x min(1, parallax / 4 deg)``
    with the relative pose ``(score, R, t)``; None where too few points agree. Appends the pair's
    record (shared detections, triangulated inliers, parallax) to ``records``."""
    m = d.valid[i] & d.valid[j]
    T = m.shape[0]
    rec = {"cams": (int(i), int(j)), "shared": int(m.sum()), "inliers": 0, "parallax_deg": 0.0}
    records.append(rec)
    if m.sum() < opts.min_pair_points:
        return None
    e = essential_pose(d.xn[i][m], d.xn[j][m], float(np.sqrt(d.thr[i] * d.thr[j])), rng)
    if e is None:
        return None
    R, tt, inl = e
    use = np.zeros((2,) + m.shape, bool)
    use[0][m], use[1][m] = inl, inl
    Rp = np.stack([np.broadcast_to(np.eye(3), (T, 3, 3)), np.broadcast_to(R, (T, 3, 3))])
    tp = np.stack([np.zeros((T, 3)), np.broadcast_to(tt, (T, 3))])
    X, _ = triangulate(d.xn[[i, j]], d.conf[[i, j]], use, Rp, tp, d.f[[i, j]], opts.gate_px, 2 * opts.f_scale_px)
    good = np.isfinite(X).all(-1)
    rec["inliers"] = int(good.sum())
    rec["parallax_deg"] = parallax_deg(R, tt, X[good])
    if good.sum() < opts.min_pair_points:
        return None
    return good.sum() * min(1.0, rec["parallax_deg"] / 4.0), R, tt


def _score_pairs(d: _Detections, pairs: list[tuple[int, int]], opts: MvgConfig, rng: np.random.Generator,
                 records: list) -> list[tuple]:
    """``(score, i, j, R, t)`` of every pair of ``pairs`` with a consistent essential matrix."""
    scored = []
    for i, j in pairs:
        r = _score_pair(d, i, j, opts, rng, records)
        if r is not None:
            scored.append((r[0], i, j, r[1], r[2]))
    return scored


def _candidate_pairs(d: _Detections, ref: int, opts: MvgConfig, rng: np.random.Generator, records: list
                     ) -> list[tuple]:
    """The reference camera's pairs, best score first (the other static pairs only if the
    reference pairs with nobody); ValueError when no pair is consistent."""
    static = d.static
    scored = _score_pairs(d, [(ref, j) for j in static if j != ref], opts, rng, records)
    if not scored:
        others = [(i, j) for a, i in enumerate(static) for j in static[a + 1:] if ref not in (i, j)]
        scored = _score_pairs(d, others, opts, rng, records)
    if not scored:
        raise ValueError("no pair of static cameras shares enough confident keypoints with a consistent "
                         f"essential matrix (needs >= {opts.min_pair_points} shared detections)")
    scored.sort(key=lambda r: -r[0])
    return scored


# ---------------------------------------------------------------------------------------------
# step 3-4: triangulation, further static cameras, bundle adjustment

def _stack_poses(C: int, T: int, Rs: dict, ts: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``{camera: pose}`` -> ``R (C, T, 3, 3)``, ``t (C, T, 3)`` (NaN for the others), placed ``(C, T)``."""
    Rall = np.full((C, T, 3, 3), np.nan)
    tall = np.full((C, T, 3), np.nan)
    for c in Rs:
        Rall[c], tall[c] = Rs[c], ts[c]
    have = np.isfinite(tall).all(-1)
    return Rall, tall, have


def _triangulate_placed(d: _Detections, Rs: dict, ts: dict, opts: MvgConfig) -> tuple[np.ndarray, np.ndarray]:
    """Points ``(T, K, 3)`` and their views ``(C, T, K)`` from the cameras placed in ``Rs``, ``ts``."""
    C, T = d.valid.shape[:2]
    Rall, tall, have = _stack_poses(C, T, Rs, ts)
    return triangulate(d.xn, d.conf, d.valid & have[..., None], Rall, tall, d.f, opts.gate_px, 2 * opts.f_scale_px)


def _resect_static(d: _Detections, Rs: dict, ts: dict, opts: MvgConfig, rng: np.random.Generator
                   ) -> tuple[dict, dict, np.ndarray, np.ndarray, dict]:
    """Step 3: every further static camera by PnP on the points triangulated so far (the one that sees
    the most first), re-triangulating after each; a failure is retried once more points exist.
    Returns the poses (new dicts), points, views and per-camera PnP stats."""
    Rs, ts = dict(Rs), dict(ts)
    pnp_info: dict = {}
    X, used = _triangulate_placed(d, Rs, ts, opts)
    pending = [c for c in d.static if c not in Rs]
    failed: set[int] = set()
    while pending:
        have_pt = np.isfinite(X).all(-1)
        counts = {c: int((d.valid[c] & have_pt).sum()) for c in pending}
        c = -max((counts[k], -k) for k in pending)[1]
        m = d.valid[c] & have_pt
        res = pnp(X[m], d.xn[c][m], float(d.thr[c]), rng, 500, max(12, opts.min_frame_points))
        pnp_info[int(c)] = {"points": counts[c], "inliers": 0 if res is None else int(res[2].sum())}
        pending.remove(c)
        if res is None:
            failed.add(c)
            continue
        Rs[c], ts[c] = res[0], res[1]
        X, used = _triangulate_placed(d, Rs, ts, opts)
        pending += sorted(failed)  # more points now: retry earlier failures
        failed.clear()
    return Rs, ts, X, used, pnp_info


def _adjust_static(d: _Detections, anchor: int, partner: int, Rs: dict, ts: dict, X: np.ndarray, used: np.ndarray,
                   opts: MvgConfig, rng: np.random.Generator) -> tuple[dict, dict, np.ndarray, np.ndarray, dict]:
    """Step 4: bundle adjustment of the static poses and at most ``ba_max_points`` points (drawn
    with ``rng``), then every point re-triangulated -> poses, points, views, BA stats."""
    if len(Rs) < 2:
        return Rs, ts, X, used, {}
    C = d.valid.shape[0]
    have_pt = np.isfinite(X).all(-1).ravel()
    pts = np.nonzero(have_pt)[0]
    if len(pts) > opts.ba_max_points:
        pts = np.sort(rng.choice(pts, opts.ba_max_points, replace=False))
    cams = sorted(Rs)
    U = used.reshape(C, -1)[:, pts]  # (C, n)
    oc, op = np.nonzero(U)
    n_id = pts[op]
    ox = d.xn.reshape(C, -1, 2)[oc, n_id]
    ow = d.conf.reshape(C, -1)[oc, n_id]
    Rs, ts, _, ba = bundle_adjust(cams, anchor, partner, Rs, ts, X.reshape(-1, 3)[pts], oc, op, ox, ow,
                                  d.f, opts.f_scale_px, opts.ba_max_nfev)
    X, used = _triangulate_placed(d, Rs, ts, opts)
    return Rs, ts, X, used, ba


def _static_median_px(d: _Detections, Rs: dict, ts: dict, X: np.ndarray, opts: MvgConfig) -> float:
    """Median residual (pixels, undistorted) over every static observation of a triangulated point;
    cameras not placed count as gated out (``gate_px``)."""
    errs = []
    have_pt = np.isfinite(X).all(-1)
    for c in d.static:
        m = d.valid[c] & have_pt
        if c not in Rs:
            errs.append(np.full(int(m.sum()), opts.gate_px))
            continue
        Y = X[m] @ Rs[c].T + ts[c]
        u = Y[:, :2] / np.maximum(Y[:, 2:], 1e-9)
        errs.append(np.linalg.norm(u - d.xn[c][m], axis=-1) * d.f[c])
    e = np.concatenate(errs) if errs else np.zeros(0)
    return float(np.median(e)) if len(e) else float("inf")


def _solve_static(d: _Detections, anchor: int, partner: int, R12: np.ndarray, t12: np.ndarray, opts: MvgConfig,
                  rng: np.random.Generator) -> _StaticSolution:
    """Static cameras grown from one initial pair by PnP, then bundle-adjusted; with their median
    reprojection residual (pixels, undistorted) as the score."""
    Rs: dict[int, np.ndarray] = {anchor: np.eye(3), partner: R12}
    ts: dict[int, np.ndarray] = {anchor: np.zeros(3), partner: np.asarray(t12, np.float64)}
    Rs, ts, X, used, pnp_info = _resect_static(d, Rs, ts, opts, rng)
    Rs, ts, X, used, ba = _adjust_static(d, anchor, partner, Rs, ts, X, used, opts, rng)
    return _StaticSolution(anchor=anchor, partner=partner, Rs=Rs, ts=ts, X=X, used=used, pnp=pnp_info, ba=ba,
                           median_px=_static_median_px(d, Rs, ts, X, opts))


# ---------------------------------------------------------------------------------------------
# step 5: moving cameras

def _pnp_frames(d: _Detections, c: int, Xp: np.ndarray, frames: np.ndarray, Rall: np.ndarray, tall: np.ndarray,
                frame_ok: np.ndarray, opts: MvgConfig, rng: np.random.Generator) -> int:
    """PnP of moving camera ``c`` in each of ``frames (T,)`` against the points ``Xp (T, K, 3)``;
    writes the poses into ``Rall``, ``tall`` and marks ``frame_ok`` in place; returns how many it placed."""
    n = 0
    for tt in np.nonzero(frames)[0]:
        m = d.valid[c, tt] & np.isfinite(Xp[tt]).all(-1)
        res = pnp(Xp[tt][m], d.xn[c, tt][m], float(d.thr[c]), rng, 100, opts.min_frame_points)
        if res is None:
            continue
        Rall[c, tt], tall[c, tt] = res[0], res[1]
        frame_ok[c, tt] = True
        n += 1
    return n


def _complete_track(d: _Detections, c: int, X_o: np.ndarray, Rall: np.ndarray, tall: np.ndarray,
                    frame_ok: np.ndarray, opts: MvgConfig, record: dict) -> None:
    """Moving camera ``c``'s unmeasured frames interpolated, then (smoothing on) its span of measured
    frames refined against ``X_o`` and the frames outside it held; in place in ``Rall``, ``tall``,
    ``frame_ok`` (frames with ``min_frame_points`` residuals under ``gate_px``); stats in ``record``."""
    measured = frame_ok[c].copy()
    Rall[c], tall[c] = interpolate_poses(Rall[c], tall[c], measured)
    idx = np.nonzero(measured)[0]
    if len(idx) and (opts.smooth_rot > 0 or opts.smooth_pos > 0):
        a, b = idx[0], idx[-1] + 1
        obs = d.valid[c, a:b] & np.isfinite(X_o[a:b]).all(-1)
        Rn, tn, err, record["track"] = smooth_track(
            Rall[c, a:b], tall[c, a:b], X_o[a:b], d.xn[c, a:b], d.conf[c, a:b], obs, float(d.f[c]), opts.smooth_rot,
            opts.smooth_pos, opts.f_scale_px, opts.track_max_iters)
        Rall[c, a:b], tall[c, a:b] = Rn, tn
        frame_ok[c] = False
        frame_ok[c, a:b] = (np.nan_to_num(err, nan=np.inf) < opts.gate_px).sum(-1) >= opts.min_frame_points
        Rall[c, :a], tall[c, :a] = Rn[0], tn[0]
        Rall[c, b:], tall[c, b:] = Rn[-1], tn[-1]


def _register_moving(d: _Detections, Rs: dict, ts: dict, X: np.ndarray, opts: MvgConfig, rng: np.random.Generator,
                     records: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Step 5: the moving cameras per frame (PnP against the static points; with several moving
    cameras a second pass against every other placed camera's points), then interpolated and
    refined. Returns ``R (C, T, 3, 3)``, ``t (C, T, 3)``, ``frame_ok (C, T)`` and the points
    re-triangulated by every placed camera (``X`` itself without moving cameras)."""
    C, T = d.valid.shape[:2]
    Rall, tall, _ = _stack_poses(C, T, Rs, ts)
    frame_ok = np.zeros((C, T), bool)
    frame_ok[list(Rs)] = True
    mov = [c for c in range(C) if d.moving[c]]
    for c in mov:
        records[int(c)] = {"pass1": _pnp_frames(d, c, X, np.ones(T, bool), Rall, tall, frame_ok, opts, rng)}
    for c in mov:
        X_o = X
        if len(mov) > 1:
            # points from every other placed camera (static + the other moving cameras' measured frames)
            others = frame_ok.copy()
            others[c] = False
            X_o, _ = triangulate(d.xn, d.conf, d.valid & others[..., None], Rall, tall, d.f, opts.gate_px,
                                 2 * opts.f_scale_px)
            records[int(c)]["pass2"] = _pnp_frames(d, c, X_o, ~frame_ok[c], Rall, tall, frame_ok, opts, rng)
        _complete_track(d, c, X_o, Rall, tall, frame_ok, opts, records[int(c)])
        records[int(c)]["measured"] = int(frame_ok[c].sum())
    if mov:
        X, _ = triangulate(d.xn, d.conf, d.valid & frame_ok[..., None], Rall, tall, d.f, opts.gate_px,
                           2 * opts.f_scale_px)
    return Rall, tall, frame_ok, X


# ---------------------------------------------------------------------------------------------
# the reference camera's frame, the scale, the residuals

def _to_reference(Rall: np.ndarray, tall: np.ndarray, X: np.ndarray, Rr: np.ndarray, tr: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses ``(C, T, ...)`` and points ``(T, K, 3)`` into the frame of the camera with pose ``Rr``, ``tr``."""
    Rall = Rall @ Rr.T
    tall = tall - np.einsum("ctij,j->cti", Rall, tr)
    X = X @ Rr.T + tr
    return Rall, tall, X


def _scale_factor(mode: str, fmt: KeypointFormat | None, X: np.ndarray, Rall: np.ndarray, tall: np.ndarray,
                  ref: int, other: int) -> tuple[float, str]:
    """``(factor, mode)``: ``body`` from the limb lengths where they can be measured, else ``baseline``
    (camera ``other``'s centre at distance 1 from the reference's, the origin)."""
    s = None
    if mode == "body":
        s = _limb_scale(X, fmt)
        if s is None:
            mode = "baseline"
    if s is None:
        cp = -Rall[other, 0].T @ tall[other, 0]
        s = 1.0 / max(float(np.linalg.norm(cp)), 1e-12)
    return s, mode


def _reprojection_px(d: _Detections, Rall: np.ndarray, tall: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``(C,)`` median raw-pixel residual of each camera's usable detections of triangulated points."""
    C = d.valid.shape[0]
    reproj = np.full(C, np.nan)
    for c in range(C):
        m = d.valid[c] & np.isfinite(X).all(-1) & np.isfinite(tall[c]).all(-1)[:, None]
        if not m.any():
            continue
        tt_idx, k_idx = np.nonzero(m)
        u, _ = project_normalized(Rall[c, tt_idx], tall[c, tt_idx], X[tt_idx, k_idx])
        px = to_pixels(u, d.K[c], None if d.dist is None else d.dist[c])
        reproj[c] = float(np.median(np.linalg.norm(px - d.kp2d[c, tt_idx, k_idx, :2], axis=-1)))
    return reproj


# ---------------------------------------------------------------------------------------------
def relative_cameras(kp2d: np.ndarray, K: np.ndarray, dist: np.ndarray | None, moving: np.ndarray,
                     rng: np.random.Generator | None = None, *, keypoint_format: KeypointFormat | str | None = None,
                     options: MvgConfig | None = None, **overrides) -> MvgResult:
    """Camera poses (static and per-frame moving) and 3D keypoints from 2D keypoints (module docstring).

    ``kp2d (C, T, K, 3)`` pixels + confidence (raw, distorted image), ``K (C, 3, 3)``, ``dist (C, 5) | None``,
    ``moving (C,)`` bool. ``rng`` seeds every random choice (default ``default_rng(0)``).
    ``keypoint_format`` (a format or its name) enables ``scale="body"``. ``options``: the knobs
    (:class:`~smartmocap.fitting.config.MvgConfig`, the fit config's ``init.mvg``; default its
    defaults); keyword ``overrides`` replace single fields of it (``min_conf=0.5``, ``init_pairs=1``, ...).

    Raises ValueError for fewer than two static cameras, bad shapes, or when no static pair has
    ``min_pair_points`` shared confident detections with a consistent essential matrix.
    """
    t_start = time.perf_counter()
    opts = options if options is not None else MvgConfig()
    if overrides:
        opts = dataclasses.replace(opts, **overrides)
    rng = np.random.default_rng(0) if rng is None else rng
    kp2d, K, dist, moving, static = _check_inputs(kp2d, K, dist, moving)
    scale, fmt = _scale_mode(opts.scale, keypoint_format)
    d = _detections(kp2d, K, dist, moving, static, opts)
    info: dict = {"pairs": [], "pnp": {}, "moving": {}}
    ref = _most_confident(d, static)
    info["reference"] = int(ref)

    scored = _candidate_pairs(d, ref, opts, rng, info["pairs"])
    trials = [_solve_static(d, i, j, R12, t12, opts, rng) for _, i, j, R12, t12 in scored[:max(1, opts.init_pairs)]]
    info["initial_pairs_tried"] = [{"pair": (int(r.anchor), int(r.partner)), "placed": r.placed,
                                    "median_px": r.median_px} for r in trials]
    best = min(trials, key=lambda r: (-r.placed, r.median_px))
    anchor, partner, Rs, ts = best.anchor, best.partner, best.Rs, best.ts
    info["initial_pair"] = (int(anchor), int(partner))
    info["pnp"], info["ba"] = best.pnp, best.ba

    Rall, tall, frame_ok, X = _register_moving(d, Rs, ts, best.X, opts, rng, info["moving"])

    if ref not in Rs:
        ref = _most_confident(d, [c for c in static if c in Rs])
        info["reference"] = int(ref)
    Rall, tall, X = _to_reference(Rall, tall, X, Rs[ref], ts[ref])
    other = partner if partner != ref else anchor
    s, scale = _scale_factor(scale, fmt, X, Rall, tall, ref, other)
    tall, X = tall * s, X * s
    Rall[ref], tall[ref] = np.eye(3), 0.0
    info["scale"] = {"mode": scale, "factor": float(s), "pair": (int(ref), int(other)) if scale == "baseline" else None}

    ok = np.isfinite(tall).all(-1).any(-1)
    reproj = _reprojection_px(d, Rall, tall, X)
    info["frame_ok"] = frame_ok & ok[:, None]
    info["triangulated"] = int(np.isfinite(X).all(-1).sum())
    info["seconds"] = time.perf_counter() - t_start
    return MvgResult(R_w2c=Rall, t_w2c=tall, points_w=X, ok=ok, reprojection_px=reproj, info=info)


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
