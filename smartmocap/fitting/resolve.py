"""Cameras re-solved against the fitted body, before the final stage (issue 20).

The initializer places the cameras from the keypoints alone: multi-view geometry treats every
detection as a free 3D point, and on a thin structure (a person moving in place) with the noise of
real detectors that leaves the static cameras' relative poses poorly pinned (tens of centimetres
at 5 m), while the moving cameras' per-frame poses come from the initial, rough body. Held or
nudged by gradient steps, a camera keeps the basin it started in. Once the stitched body is good
(its limbs rigid, its motion smooth and shared by every view), each camera is solved again
against it, with the body held:

- a **static camera**: one pose for all its frames, from two candidates, its current pose and a
  PnP-RANSAC over every frame's points; each refined by robust least squares (soft-L1) and the
  one with the lower robust reprojection cost kept;
- a **moving camera**: its whole trajectory, from two candidates, its current poses and per-frame
  PnP-RANSAC (frames PnP cannot place interpolated); each refined with the robust reprojection
  plus the second differences of its rotation and centre (``mvg_track.smooth_track``, the
  smoothness weights of ``init.mvg``) and the lower cost kept, unless the camera's own track
  reprojects better still (then it is kept: its smoothness is the fit's, and the re-solve is there
  to leave a wrong basin, not to re-smooth a right one).

A camera that still disagrees with the body after it is re-solved (its detections follow another
person, or nothing at all) is **set aside** (:func:`set_aside_cameras`): its median residual
against the body is compared with the other cameras' (the noise they measure), and beyond
``set_aside_ratio`` times theirs its detections are dropped from the rest of the fit, with a
warning and a line in summary.json, instead of being trusted.

The robust scale and the RANSAC threshold come from the camera's own residuals against the body
(their median, the noise it measures), not a fixed number of pixels. A camera with too few
observed points keeps its poses. :func:`resolve_cameras` works on the one whole-sequence problem
and reports per camera the residual before and after, how far it moved and which candidate won.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from smartmocap.fitting.data import FitData
from smartmocap.fitting.mvg_solvers import normalize_pixels, pnp, project_normalized
from smartmocap.fitting.mvg_track import interpolate_poses, smooth_track
from smartmocap.fitting.problem import EnergyContext
from smartmocap.fitting.state import State


@dataclass
class ResolveConfig:
    """Re-solving every camera against the body before the final stage (module docstring)."""

    enabled: bool = True
    """Re-solve the cameras before the final stage."""
    rounds: int = 3
    """Times the cameras are re-solved: once before the final stage's phases, then each further
    round after them, followed by the final stage's last phase again (body and cameras
    alternated)."""
    min_conf: float = 0.3
    """Detections with at least this confidence are used."""
    scale_factor: float = 1.0
    """Soft-L1 scale of the robust fit = this x the camera's median residual against the body."""
    ransac_factor: float = 3.0
    """PnP-RANSAC inlier threshold = this x the camera's median residual against the body."""
    min_px: float = 2.0
    """Floor (pixels) of both: a residual at the noise floor of exact detections is not a scale."""
    min_points: int = 12
    """Observed points a static camera needs to be re-solved (a moving camera's frame: ``init.mvg.min_frame_points``)."""
    max_nfev: int = 50
    """Most residual evaluations of a static camera's refinement."""
    set_aside_ratio: float = 4.0
    """With three or more cameras, one whose median residual against the body, re-solved, is over
    this many times the median of the other cameras' is set aside (its detections unused for the
    rest of the fit; :func:`set_aside_cameras`). 0: never."""

    def validate(self) -> None:
        for name in ("scale_factor", "ransac_factor", "min_px"):
            if not getattr(self, name) > 0:
                raise ValueError(f"resolve.{name} must be > 0 (got {getattr(self, name)!r})")
        if not 0.0 <= self.min_conf <= 1.0:
            raise ValueError(f"resolve.min_conf must be in [0, 1] (got {self.min_conf!r})")
        if self.min_points < 6:
            raise ValueError(f"resolve.min_points must be >= 6 (got {self.min_points!r})")
        if not self.set_aside_ratio >= 0 or 0 < self.set_aside_ratio <= 1:
            raise ValueError(f"resolve.set_aside_ratio must be 0 (off) or > 1 (got {self.set_aside_ratio!r})")
        if self.rounds < 1:
            raise ValueError(f"resolve.rounds must be >= 1 (got {self.rounds!r})")
        if self.max_nfev < 1:
            raise ValueError(f"resolve.max_nfev must be >= 1 (got {self.max_nfev!r})")


def soft_l1_cost(r_px: np.ndarray, w: np.ndarray, scale: float) -> float:
    """Robust cost of pixel residual components ``r_px (..., 2)`` with weights ``w (...)``:
    ``sum w * 2 s^2 (sqrt(1 + (r / s)^2) - 1)`` over components (scipy's ``soft_l1``, times 2)."""
    z = (r_px / scale) ** 2
    return float((w[..., None] * 2 * scale**2 * (np.sqrt(1 + z) - 1)).sum())


def pixel_residuals(R: np.ndarray, t: np.ndarray, X: np.ndarray, xn: np.ndarray, f: float) -> np.ndarray:
    """``(..., 2)`` residuals in pixels of points ``X (..., 3)`` seen at normalized ``xn (..., 2)``
    by poses ``R (..., 3, 3)``, ``t (..., 3)`` (broadcast); behind the camera: 1e6 px."""
    u, z = project_normalized(R, t, X)
    return np.where((z > 0)[..., None], (u - xn) * f, 1e6)


def _pose_functions(R0: np.ndarray, t0: np.ndarray, X: np.ndarray, xn: np.ndarray, w: np.ndarray, f: float):
    """``(pose, residuals)`` of one pose about ``(R0, t0)``, parameters ``p (6,)``: a left rotation
    increment (rotation vector) and the centre's offset; ``residuals(p)`` the weighted pixel
    residuals of ``X (M, 3)`` against ``xn (M, 2)`` (``w (M,)``), flattened."""
    c0 = -R0.T @ t0
    sw = np.sqrt(w)[:, None]

    def pose(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        R = Rotation.from_rotvec(p[:3]).as_matrix() @ R0
        return R, -R @ (c0 + p[3:])

    def residuals(p: np.ndarray) -> np.ndarray:
        return (pixel_residuals(*pose(p), X, xn, f) * sw).ravel()

    return pose, residuals


def _refine_static(R0: np.ndarray, t0: np.ndarray, X: np.ndarray, xn: np.ndarray, w: np.ndarray, f: float,
                   scale: float, max_nfev: int) -> tuple[np.ndarray, np.ndarray]:
    """One pose ``(R, t)`` refined from ``(R0, t0)`` on points ``X (M, 3)`` / ``xn (M, 2)`` / ``w (M,)``:
    robust (soft-L1, ``scale`` pixels) least squares over a left rotation increment and the centre."""
    pose, residuals = _pose_functions(R0, t0, X, xn, w, f)
    sol = least_squares(residuals, np.zeros(6), loss="soft_l1", f_scale=scale, max_nfev=max_nfev, x_scale="jac")
    return pose(sol.x)


def pose_std(R: np.ndarray, t: np.ndarray, X: np.ndarray, xn: np.ndarray, w: np.ndarray, f: float,
             scale: float) -> tuple[float, float]:
    """How well the points pin one static pose: ``(centre_std_cm, rotation_std_deg)``, the square
    roots of the traces of the centre and rotation blocks of ``sigma^2 (J^T W J)^-1``, with J the
    pixel residuals' Jacobian in (left rotation increment, centre), W the soft-L1 weights at
    ``scale`` and sigma the residuals' robust spread (1.4826 x their median absolute value). The
    body is taken as exact and the detections' errors as independent, so it is a lower bound;
    a thin structure (a person in place, seen from afar) shows as a large centre spread."""
    _, res = _pose_functions(R, t, X, xn, w, f)
    r = res(np.zeros(6))
    J = np.empty((r.size, 6))
    for k, h in enumerate([1e-6] * 3 + [1e-5] * 3):  # central differences
        e = np.zeros(6)
        e[k] = h
        J[:, k] = (res(e) - res(-e)) / (2 * h)
    wr = 1.0 / np.sqrt(1.0 + (r / scale) ** 2)  # soft-L1 IRLS weights
    sigma = 1.4826 * float(np.median(np.abs(r)))
    try:
        cov = np.linalg.inv(J.T @ (J * wr[:, None])) * sigma**2
    except np.linalg.LinAlgError:
        return float("inf"), float("inf")
    d = np.clip(np.diag(cov), 0.0, None)
    return float(np.sqrt(d[3:].sum()) * 100), float(np.degrees(np.sqrt(d[:3].sum())))


def _scale(r_px: np.ndarray, cfg: ResolveConfig) -> float:
    """The robust scale (pixels) of residual norms ``r_px``: ``scale_factor`` x their median, at least ``min_px``."""
    return max(cfg.scale_factor * float(np.median(r_px)), cfg.min_px)


def _best_candidate(starts: dict, refine, residuals, w: np.ndarray, cfg: ResolveConfig, rescales: int
                    ) -> tuple[str, np.ndarray, np.ndarray, float]:
    """The candidate poses ``starts`` (name -> ``(R, t)``, ``"current"`` first) each refined
    ``rescales`` times by ``refine(R, t, scale)``, the robust scale re-measured from its own
    residuals (``residuals(R, t) -> (M, 2)`` pixels, weights ``w (M,)``) each time (a wrong start's
    residuals overstate the noise), and compared at the smallest scale found. Returns ``(name, R,
    t, scale)``; ``name`` is ``"kept"`` with the current pose when no refined candidate lowers its
    cost."""
    def scale_of(R, t):
        return _scale(np.linalg.norm(residuals(R, t), axis=-1), cfg)

    solved = {}
    for name, (R, t) in starts.items():
        for _ in range(rescales):
            R, t = refine(R, t, scale_of(R, t))
        solved[name] = (R, t)
    scale = min(scale_of(R, t) for R, t in solved.values())
    costs = {name: soft_l1_cost(residuals(R, t), w, scale) for name, (R, t) in solved.items()}
    name = min(costs, key=costs.get)
    if costs[name] >= soft_l1_cost(residuals(*starts["current"]), w, scale):
        return "kept", *starts["current"], scale
    return name, *solved[name], scale


def solve_static(R0: np.ndarray, t0: np.ndarray, X: np.ndarray, xn: np.ndarray, w: np.ndarray, f: float,
                 cfg: ResolveConfig, rng: np.random.Generator, rescales: int = 3) -> tuple[np.ndarray, np.ndarray, dict]:
    """A static camera's pose against the body: ``R0 (3, 3)``, ``t0 (3,)`` current; ``X (M, 3)``
    body points, ``xn (M, 2)`` normalized detections, ``w (M,)`` weights, ``f`` focal (pixels).
    Candidates: the current pose and a PnP-RANSAC, chosen by :func:`_best_candidate`. Returns
    ``(R, t, info)`` (module docstring)."""
    def residuals(R, t):
        return pixel_residuals(R, t, X, xn, f)

    r0 = np.linalg.norm(residuals(R0, t0), axis=-1)
    starts = {"current": (R0, t0)}
    found = pnp(X, xn, max(cfg.ransac_factor * float(np.median(r0)), cfg.min_px) / f, rng, 500, cfg.min_points)
    if found is not None:
        starts["pnp"] = found[:2]
    name, R, t, scale = _best_candidate(
        starts, lambda R, t, sc: _refine_static(R, t, X, xn, w, f, sc, cfg.max_nfev), residuals, w, cfg, rescales)
    std_cm, std_deg = pose_std(R, t, X, xn, w, f, scale)
    return R, t, {"chosen": name, "residual_px": [float(np.median(r0)), float(np.median(np.linalg.norm(residuals(R, t), axis=-1)))],
                  "scale_px": scale, "points": int(len(X)), "centre_std_cm": std_cm, "rotation_std_deg": std_deg}


def solve_moving(R0: np.ndarray, t0: np.ndarray, X: np.ndarray, xn: np.ndarray, w: np.ndarray, obs: np.ndarray,
                 f: float, cfg: ResolveConfig, smooth_rot: float, smooth_pos: float, min_frame_points: int,
                 max_iters: int, rng: np.random.Generator, rescales: int = 3) -> tuple[np.ndarray, np.ndarray, dict]:
    """A moving camera's trajectory against the body: ``R0 (T, 3, 3)``, ``t0 (T, 3)`` current;
    ``X (T, K, 3)`` body points, ``xn (T, K, 2)`` normalized detections, ``w (T, K)`` weights,
    ``obs (T, K)`` usable. Candidates: the current track and a per-frame PnP-RANSAC track, each
    refined with the track's smoothness, chosen by :func:`_best_candidate` (the current track kept
    unless one reprojects better). Returns ``(R, t, info)`` (module docstring)."""
    def residuals(R, t):
        return pixel_residuals(R[:, None], t[:, None], X, xn, f)[obs]  # (M, 2)

    def refine(R, t, scale):
        return smooth_track(R, t, X, xn, w, obs, f, smooth_rot, smooth_pos, scale, max_iters)[:2]

    r0 = np.linalg.norm(residuals(R0, t0), axis=-1)
    thr = max(cfg.ransac_factor * float(np.median(r0)), cfg.min_px) / f
    Rp, tp = R0.copy(), t0.copy()
    measured = np.zeros(len(R0), bool)
    for tt in range(len(R0)):
        found = pnp(X[tt][obs[tt]], xn[tt][obs[tt]], thr, rng, 100, min_frame_points)
        if found is not None:
            Rp[tt], tp[tt], measured[tt] = found[0], found[1], True
    starts = {"current": (R0, t0)}
    if measured.any():
        starts["pnp"] = interpolate_poses(Rp, tp, measured)
    name, R, t, scale = _best_candidate(starts, refine, residuals, w[obs], cfg, rescales)
    return R, t, {"chosen": name, "residual_px": [float(np.median(r0)), float(np.median(np.linalg.norm(residuals(R, t), axis=-1)))],
                  "scale_px": scale, "pnp_frames": int(measured.sum()), "frames": int(len(R0))}


def _moved(R0: np.ndarray, t0: np.ndarray, R: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """Mean centre displacement (cm) and rotation (deg) between two pose sets ``(..., 3, 3)``, ``(..., 3)``."""
    c0 = -np.einsum("...ji,...j->...i", R0, t0)
    c1 = -np.einsum("...ji,...j->...i", R, t)
    cos = (np.einsum("...ij,...ij->...", R0, R) - 1) / 2
    return float(np.linalg.norm(c1 - c0, axis=-1).mean() * 100), float(np.degrees(np.arccos(np.clip(cos, -1, 1))).mean())


def resolve_cameras(state: State, data: FitData, ctx: EnergyContext, cfg: ResolveConfig, mvg, seed: int
                    ) -> tuple[State, dict]:
    """``state`` (one whole-sequence problem) with every camera re-solved against its body ->
    ``(state, info)`` (module docstring); ``mvg`` is the fit's ``init.mvg`` (its track smoothness,
    ``min_frame_points`` and ``track_max_iters``). Unchanged when off or for a multi-problem state."""
    if not cfg.enabled:
        return state, {"enabled": False}
    if state.transl.shape[0] != 1:
        return state, {"enabled": True, "resolved": False}
    T = data.num_frames
    with torch.no_grad():
        problem = state.problem(data.moving, data.K, refine_focal=state.log_focal is not None)
        X = problem.posed(ctx, soles=False)["kp3d"][0, :T].double().cpu().numpy()  # (T, K, 3)
        K = problem.rig.intrinsics()[0].double().cpu().numpy()  # (C, 3, 3), with any refined focal
    R_all = state.R_w2c[0, :, :T].double().cpu().numpy()  # (C, T, 3, 3)
    t_all = state.t_w2c[0, :, :T].double().cpu().numpy()
    kp = data.kp2d.double().cpu().numpy()
    conf = data.conf.double().cpu().numpy() * ctx.keypoint_valid.cpu().numpy()  # (C, T, K)
    kw = ctx.keypoint_weights.double().cpu().numpy()
    xn = normalize_pixels(kp, K, data.dist.double().cpu().numpy())
    f = 0.5 * (K[:, 0, 0] + K[:, 1, 1])
    rng = np.random.default_rng(seed)
    moving = data.moving.cpu().numpy()
    R_new, t_new = R_all.copy(), t_all.copy()
    info: dict = {"enabled": True, "resolved": True, "cameras": {}}
    for c, name in enumerate(data.camera_names):
        obs = (conf[c] >= cfg.min_conf) & (conf[c] > 0) & np.isfinite(X).all(-1)  # (T, K)
        w = conf[c] * kw
        if moving[c]:
            if obs.sum() < mvg.min_frame_points:
                info["cameras"][name] = {"chosen": "kept (too few points)"}
                continue
            R, t, ci = solve_moving(R_all[c], t_all[c], X, xn[c], w, obs, float(f[c]), cfg, mvg.smooth_rot,
                                    mvg.smooth_pos, mvg.min_frame_points, mvg.track_max_iters, rng)
        else:
            if obs.sum() < cfg.min_points:
                info["cameras"][name] = {"chosen": "kept (too few points)"}
                continue
            R1, t1, ci = solve_static(R_all[c, 0], t_all[c, 0], X[obs], xn[c][obs], w[obs], float(f[c]), cfg, rng)
            if data.num_cameras < 2:  # the body was fitted to this one view: its spread says nothing
                ci["centre_std_cm"] = ci["rotation_std_deg"] = None
            R, t = np.broadcast_to(R1, R_all[c].shape), np.broadcast_to(t1, t_all[c].shape)
        ci["moved_cm"], ci["turned_deg"] = _moved(R_all[c], t_all[c], R, t)
        R_new[c], t_new[c] = R, t
        info["cameras"][name] = ci
    R_out, t_out = state.R_w2c.clone(), state.t_w2c.clone()
    R_out[0, :, :T] = torch.as_tensor(R_new, dtype=R_out.dtype, device=R_out.device)
    t_out[0, :, :T] = torch.as_tensor(t_new, dtype=t_out.dtype, device=t_out.device)
    if R_out.shape[2] > T:  # padding frames keep the last real frame's pose
        R_out[0, :, T:] = R_out[0, :, T - 1:T]
        t_out[0, :, T:] = t_out[0, :, T - 1:T]
    return replace(state, R_w2c=R_out, t_w2c=t_out), info


def set_aside_cameras(data: FitData, resolved: dict, cfg: ResolveConfig) -> tuple[FitData, dict]:
    """``data`` without the detections of the cameras that disagree with the body (module
    docstring), judged on ``resolved`` (:func:`resolve_cameras`' info: every camera's median
    residual after its re-solve) -> ``(data, info)``: ``info["set_aside"]`` the names,
    ``info["residual_px"]`` per camera. Needs three or more cameras with residuals (with two,
    neither is the odd one out); off with ``set_aside_ratio`` 0."""
    res = {n: c["residual_px"][1] for n, c in resolved.get("cameras", {}).items() if "residual_px" in c}
    if not cfg.enabled or cfg.set_aside_ratio == 0 or len(res) < 3:
        return data, {"set_aside": [], "tested": False}
    out = []
    for name, r in res.items():
        others = [v for k, v in res.items() if k != name]
        if r > cfg.set_aside_ratio * float(np.median(others)):
            out.append(name)
    if len(out) * 2 >= len(res):  # a majority cannot be the odd ones out: trust nobody's verdict
        out = []
    if out:
        keep = torch.tensor([n not in out for n in data.camera_names], device=data.conf.device)
        data = replace(data, conf=data.conf * keep[:, None, None].to(data.conf.dtype))
        warnings.warn(f"camera(s) {', '.join(out)} disagree with the body the other cameras see (median residual "
                      + ", ".join(f"{res[n]:.0f} px" for n in out) + " against "
                      + f"{np.median([v for k, v in res.items() if k not in out]):.0f} px): set aside, their "
                      "detections are not used; their poses are not to be trusted", stacklevel=2)
    return data, {"set_aside": out, "tested": True, "residual_px": res}
