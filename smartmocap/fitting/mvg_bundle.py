"""Bundle adjustment of the static cameras and the points (``fitting/mvg.py``'s step 4).

:func:`bundle_adjust`: robust (soft-L1) least squares on the pixel reprojection error of every
observation, over the static camera poses but the anchor's and the points, with one gauge residual
that holds the scale (``scipy.optimize.least_squares``, sparse Jacobian via ``jac_sparsity``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix, csr_matrix
from scipy.spatial.transform import Rotation

from smartmocap.fitting.mvg_solvers import project_normalized


@dataclass(frozen=True)
class _BundleProblem:
    """The fixed data of one bundle adjustment (parameters: rotation vectors ``(nf, 3)``, then
    translations ``(nf, 3)`` of the free cameras, then the points ``(N, 3)``)."""

    nf: int
    """Free cameras."""
    N: int
    """Points."""
    cam_slot: np.ndarray
    """(M,) each observation's free-camera slot (-1: the anchor)."""
    obs_p: np.ndarray
    """(M,) each observation's point."""
    obs_x: np.ndarray
    """(M, 2) normalized observations."""
    scale: np.ndarray
    """(M,) focal x weight of each observation (residuals in pixels)."""
    Ra: np.ndarray
    """(3, 3) the anchor's rotation."""
    ta: np.ndarray
    """(3,) the anchor's translation."""
    gauge_slot: int
    """The gauge camera's slot."""
    d0: float
    """The gauge camera's distance from the anchor, held."""
    gauge_w: float
    """Weight of the gauge residual."""


def _unpack(p: np.ndarray, nf: int, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parameters -> rotations ``(nf, 3, 3)``, translations ``(nf, 3)``, points ``(N, 3)``."""
    rv = p[:3 * nf].reshape(nf, 3)
    tv = p[3 * nf:6 * nf].reshape(nf, 3)
    return Rotation.from_rotvec(rv).as_matrix().reshape(nf, 3, 3), tv, p[6 * nf:].reshape(N, 3)


def _residuals(p: np.ndarray, bp: _BundleProblem) -> np.ndarray:
    """``(2M + 1,)``: weighted pixel residuals of every observation, then the gauge residual."""
    Rf, tf, P = _unpack(p, bp.nf, bp.N)
    is_free = bp.cam_slot >= 0
    Ro = np.where(is_free[:, None, None], Rf[np.maximum(bp.cam_slot, 0)], bp.Ra)
    to = np.where(is_free[:, None], tf[np.maximum(bp.cam_slot, 0)], bp.ta)
    u, _ = project_normalized(Ro, to, P[bp.obs_p])
    res = ((u - bp.obs_x) * bp.scale[:, None]).ravel()
    gs = bp.gauge_slot
    cg = -Rf[gs].T @ tf[gs]
    return np.concatenate([res, [bp.gauge_w * (np.linalg.norm(cg) - bp.d0)]])


def _sparsity(bp: _BundleProblem, n_params: int) -> csr_matrix:
    """Jacobian sparsity: each observation's two rows depend on its point and its free camera; the
    gauge row on the gauge camera."""
    nf, obs_p, cam_slot = bp.nf, bp.obs_p, bp.cam_slot
    M = len(obs_p)
    is_free = cam_slot >= 0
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
    gs = bp.gauge_slot
    rows.append(np.full(6, 2 * M))
    cols.append(np.array([3 * gs, 3 * gs + 1, 3 * gs + 2, 3 * nf + 3 * gs, 3 * nf + 3 * gs + 1, 3 * nf + 3 * gs + 2]))
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    sparsity = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * M + 1, n_params)).tocsr()
    sparsity.data[:] = 1
    return sparsity


def bundle_adjust(cams: list[int], anchor: int, gauge: int, R: dict, t: dict, X: np.ndarray, obs_c: np.ndarray,
                  obs_p: np.ndarray, obs_x: np.ndarray, obs_w: np.ndarray, f: np.ndarray, f_scale: float,
                  max_nfev: int) -> tuple[dict, dict, np.ndarray, dict]:
    """Robust BA of static poses (all but ``anchor``) and points ``X (N, 3)``.

    ``R``, ``t``: ``{camera: (3, 3)}``, ``{camera: (3,)}`` of the cameras ``cams``. Observations:
    camera ``obs_c (M,)``, point ``obs_p (M,)``, normalized ``obs_x (M, 2)``, weight ``obs_w (M,)``.
    Residuals in pixels (``f (C,)``), soft-L1 with scale ``f_scale``; the scale gauge holds
    ``gauge``'s distance from ``anchor``. Returns the refined ``R``, ``t`` (new dicts), points and
    stats (points, observations, evaluations, status, median pixel residual before and after)."""
    free = [c for c in cams if c != anchor]
    slot = {c: i for i, c in enumerate(free)}
    nf, N, M = len(free), len(X), len(obs_c)
    rv0 = np.array([Rotation.from_matrix(R[c]).as_rotvec() for c in free]).reshape(nf, 3)
    tv0 = np.array([t[c] for c in free]).reshape(nf, 3)
    p0 = np.concatenate([rv0.ravel(), tv0.ravel(), X.ravel()])
    bp = _BundleProblem(nf=nf, N=N, cam_slot=np.array([slot.get(c, -1) for c in obs_c]), obs_p=obs_p, obs_x=obs_x,
                        scale=f[obs_c] * obs_w, Ra=R[anchor], ta=t[anchor], gauge_slot=slot[gauge],
                        d0=float(np.linalg.norm(-R[gauge].T @ t[gauge])), gauge_w=100.0 * float(np.median(f)))
    r0 = _residuals(p0, bp)
    sol = least_squares(_residuals, p0, jac_sparsity=_sparsity(bp, len(p0)), loss="soft_l1", f_scale=f_scale,
                        method="trf", x_scale="jac", max_nfev=max_nfev, xtol=1e-10, ftol=1e-8, args=(bp,))
    Rf, tf, P = _unpack(sol.x, nf, N)
    R2, t2 = dict(R), dict(t)
    for c in free:
        R2[c], t2[c] = Rf[slot[c]], tf[slot[c]]
    e0 = np.linalg.norm(r0[:-1].reshape(-1, 2), axis=-1)
    e1 = np.linalg.norm(sol.fun[:-1].reshape(-1, 2), axis=-1)
    stats = {"points": int(N), "observations": int(M), "nfev": int(sol.nfev), "status": int(sol.status),
             "median_px_before": float(np.median(e0)), "median_px_after": float(np.median(e1))}
    return R2, t2, P, stats
