"""A moving camera's poses over time (``fitting/mvg.py``'s step 5): interpolation and smoothing.

:func:`interpolate_poses` fills the frames without a measured pose (slerp / linear centre inside
the measured span, held outside); :func:`smooth_track` refines all frames of a span at once:
robust reprojection error plus penalties on the second differences of the rotation and of the
camera centre, by Levenberg-Marquardt with an analytic block-banded Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.linalg import spsolve
from scipy.spatial.transform import Rotation, Slerp


def interpolate_poses(R: np.ndarray, t: np.ndarray, measured: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def _skew(v: np.ndarray) -> np.ndarray:
    """``(..., 3) -> (..., 3, 3)`` cross-product matrices, ``skew(a) @ b = a x b``."""
    o = np.zeros(v.shape[:-1])
    return np.stack([np.stack([o, -v[..., 2], v[..., 1]], -1), np.stack([v[..., 2], o, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], o], -1)], -2)


@dataclass(frozen=True)
class _Track:
    """The fixed data of one track refinement over ``n`` frames with ``M`` observations
    (parameters: left rotation increments ``(n, 3)``, then centres ``(n, 3)``)."""

    n: int
    """Frames."""
    ti: np.ndarray
    """(M,) frame of each observation."""
    ki: np.ndarray
    """(M,) keypoint of each observation."""
    Xo: np.ndarray
    """(M, 3) observed points (held fixed)."""
    xo: np.ndarray
    """(M, 2) normalized observations."""
    wo: np.ndarray
    """(M,) weight x focal (residuals in pixels)."""
    kr: float
    """Weight of the rotation's second differences (pixels per radian)."""
    kc: float
    """Weight of the centre's second differences (pixels per unit)."""
    f_scale: float
    """Soft-L1 scale (pixels)."""
    rows: np.ndarray
    """Row of each Jacobian entry (fixed sparsity pattern)."""
    cols: np.ndarray
    """Column of each Jacobian entry."""

    @property
    def nj(self) -> int:
        """Second differences (``n - 2``, at least 0)."""
        return max(self.n - 2, 0)


def _track_pattern(ti: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the Jacobian entries: reprojection rows 2M x 6 columns, then the
    rotation and centre smoothing rows, 3 x 9 each (the order :func:`_track_jacobian` fills)."""
    M, nj = len(ti), max(n - 2, 0)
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
    return np.concatenate(rr), np.concatenate(cl)


def _track_setup(R0: np.ndarray, t0: np.ndarray, X: np.ndarray, x: np.ndarray, w: np.ndarray, obs: np.ndarray,
                 f: float, lam_rot: float, lam_pos: float, f_scale: float) -> tuple[_Track, np.ndarray]:
    """The problem of :func:`smooth_track` and the initial centres ``(n, 3)``."""
    n = len(R0)
    cc = -np.einsum("tji,tj->ti", R0, t0)
    ti, ki = np.nonzero(obs)
    Xo, xo, wo = X[ti, ki], x[ti, ki], w[ti, ki] * f
    z0 = np.einsum("mj,mj->m", R0[ti, 2], Xo - cc[ti])
    depth = float(np.median(z0[z0 > 0])) if (z0 > 0).any() else 1.0
    kr, kc = lam_rot * f, lam_pos * f / depth
    rows, cols = _track_pattern(ti, n)
    return _Track(n=n, ti=ti, ki=ki, Xo=Xo, xo=xo, wo=wo, kr=kr, kc=kc, f_scale=f_scale, rows=rows, cols=cols), cc


def _track_cost(tr: _Track, R: np.ndarray, cc: np.ndarray) -> tuple[float, tuple]:
    """Cost of the poses ``R (n, 3, 3)``, centres ``cc (n, 3)`` and the terms the Jacobian reuses."""
    Y = np.einsum("mij,mj->mi", R[tr.ti], tr.Xo - cc[tr.ti])
    z = Y[:, 2]
    front = z > 1e-9
    zc = np.where(front, z, 1e-9)
    u = Y[:, :2] / zc[:, None]
    r = (u - tr.xo) * tr.wo[:, None]
    r[~front] = 0.0
    Q = R[1:] @ np.swapaxes(R[:-1], -1, -2)
    vel = Rotation.from_matrix(Q).as_rotvec() if tr.n >= 2 else np.zeros((0, 3))
    ar = (vel[1:] - vel[:-1]) * tr.kr
    ac = (cc[2:] - 2 * cc[1:-1] + cc[:-2]) * tr.kc
    s2 = (r ** 2).sum(-1)
    f_scale = tr.f_scale
    cost = float((2 * f_scale ** 2 * (np.sqrt(1 + s2 / f_scale ** 2) - 1)).sum() + (ar ** 2).sum() + (ac ** 2).sum())
    return cost, (Y, zc, u, r, s2, front, Q, ar, ac)


def _track_jacobian(tr: _Track, R: np.ndarray, st: tuple) -> csr_matrix:
    """The Jacobian ``(2M + 6 nj, 6n)`` of the residuals at poses ``R`` (``st`` from :func:`_track_cost`)."""
    Y, zc, u, r, s2, front, Q, ar, ac = st
    M, n, nj, kr, kc = len(tr.ti), tr.n, tr.nj, tr.kr, tr.kc
    eye = np.broadcast_to(np.eye(3), (nj, 3, 3))
    Ju = np.zeros((M, 2, 3))
    Ju[:, 0, 0] = Ju[:, 1, 1] = 1 / zc
    Ju[:, 0, 2] = -u[:, 0] / zc
    Ju[:, 1, 2] = -u[:, 1] / zc
    Ju *= (tr.wo * front)[:, None, None]
    J_d = Ju @ -_skew(Y)   # d r / d delta (left increment of R)
    J_c = Ju @ -R[tr.ti]   # d r / d centre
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
    return coo_matrix((np.concatenate(vals), (tr.rows, tr.cols)), shape=(2 * M + 6 * nj, 6 * n)).tocsr()


def _track_step(tr: _Track, R: np.ndarray, cc: np.ndarray, cost: float, st: tuple, lam: float
                ) -> tuple[tuple[np.ndarray, np.ndarray, float, tuple] | None, float]:
    """One Levenberg-Marquardt step (IRLS weights of the soft-L1 loss; damping raised tenfold up to
    eight times until the cost falls) -> ``((R, cc, cost, st) or None, damping)``."""
    n = tr.n
    s2, ar, ac, r = st[4], st[7], st[8], st[3]
    J = _track_jacobian(tr, R, st)
    wr = np.concatenate([np.repeat(1 / np.sqrt(1 + s2 / tr.f_scale ** 2), 2), np.ones(6 * tr.nj)])  # IRLS (soft-L1)
    res = np.concatenate([r.ravel(), ar.ravel(), ac.ravel()])
    Jw = J.multiply(wr[:, None]).tocsr()
    H = (J.T @ Jw).tocsc()
    g = J.T @ (wr * res)
    diag = H.diagonal()
    for _ in range(8):
        A = H + coo_matrix((lam * diag + 1e-9, (np.arange(6 * n), np.arange(6 * n))), shape=H.shape).tocsc()
        dp = -spsolve(A, g)
        Rn = Rotation.from_rotvec(dp[:3 * n].reshape(n, 3)).as_matrix() @ R
        cn = cc + dp[3 * n:].reshape(n, 3)
        cost_n, st_n = _track_cost(tr, Rn, cn)
        if cost_n < cost:
            return (Rn, cn, cost_n, st_n), lam
        lam *= 10
    return None, lam


def smooth_track(R0: np.ndarray, t0: np.ndarray, X: np.ndarray, x: np.ndarray, w: np.ndarray, obs: np.ndarray,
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
    tr, cc = _track_setup(R0, t0, X, x, w, obs, f, lam_rot, lam_pos, f_scale)
    R = R0.copy()
    cost, st = _track_cost(tr, R, cc)
    cost0, lam, steps = cost, 1e-3, 0
    for _ in range(max_iters):
        new, lam = _track_step(tr, R, cc, cost, st, lam)
        if new is None:
            break
        Rn, cn, cost_n, st_n = new
        rel = (cost - cost_n) / max(cost, 1e-12)
        R, cc, cost, st = Rn, cn, cost_n, st_n
        steps += 1
        lam = max(lam / 10, 1e-7)
        if rel < 1e-7:
            break
    t = -np.einsum("tij,tj->ti", R, cc)
    Y, zc, u, r, s2, front = st[:6]
    err = np.full(obs.shape, np.nan)
    err[tr.ti, tr.ki] = np.where(front, np.linalg.norm(u - tr.xo, axis=-1) * f, np.inf)
    return R, t, err, {"steps": steps, "cost_before": cost0, "cost_after": cost}
