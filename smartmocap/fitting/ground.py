"""The ground: foot contacts, the ground plane they stand on, and the world that plane defines.

A fit's world is DEFINED by the ground (docs/FORMATS.md section 1.2): z = 0 is the plane the feet
stand on and +Z its normal, for every rig. The plane is not given by any camera; it is measured
from the motion itself:

1. :func:`contact_labels`: a foot joint (left ankle, left toe, right ankle, right toe, the
   layout of ``data/amass.py`` ``CONTACT_JOINTS``) is in contact in a frame when it is slow
   (speed below ``GroundConfig.contact_speed``, central differences) and low: the lowest vertex
   of its part of the sole (the heel for an ankle, the toes for a toe joint; ``data/amass.py``
   ``sole_vertices``, ``sole_points``) is less than ``GroundConfig.contact_height`` above the ground.
2. :func:`fit_ground_plane`: the plane ``z = a x + b y + c`` through the contact runs' sole
   points (per run its lowest third, :func:`plant_points`, so the plane is not lifted by the slow
   moments of heel strike and toe-off; each place a foot was planted is one measurement, however
   long or however often its contact flickered there), robust (Cauchy reweighting), with a ridge
   prior on the slope (``GroundConfig.slope_prior``): a person standing in place measures the
   height well and the tilt hardly at all, and keeps the current vertical then.
3. :func:`estimate_ground`: labels and plane alternated (``GroundConfig.rounds``), the first
   labels against the lowest decile of the sole heights.
4. :func:`level_transform`: the rigid world change ``x' = R x + t`` that puts that plane at
   z = 0 with +Z its normal (the smallest rotation, about the contacts' centroid).

The fitter (``fitting/stages.py``) labels the contacts of every problem before each stage, and
levels whole-sequence states (initialization, before the final stage, the result) with the
plane; the contact energies (``energies.py`` ``contact_height``, ``contact_slide``) then hold
the planted feet on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from smartmocap.data.amass import CONTACT_INDEX, sole_points
from smartmocap.fitting.state import State
from smartmocap.fitting.stitch import move_state


@dataclass
class GroundConfig:
    """Contact labels and the ground plane (module docstring)."""

    contact_speed: float = 0.6
    """A foot joint can be in contact when slower than this (m/s; HuMoR's 0.005 m per frame at 120 fps)."""
    contact_height: float = 0.03
    """... and when the lowest vertex of its part of the sole is less than this (m) above the ground."""
    slope_prior: float = 0.05
    """Standard deviation of the ground's slope (tan of its tilt; 0.05: about 3 deg, how far the
    initializer's vertical may be off) that the plane fit assumes before the contacts speak. A
    straight walk measures the slope along the path well and the one across it (the feet's 20 cm
    apart, soles known to 2-3 cm) hardly at all: the prior keeps the vertical there."""
    height_noise: float = 0.02
    """Standard deviation (m) of a contact's sole height about the plane (fit noise and the foot's roll)."""
    rounds: int = 3
    """Alternations of labels and plane."""
    min_runs: int = 2
    """Fewer planted places than this (contact runs more than 10 cm apart): no plane (the current
    ground is kept)."""
    level: bool = True
    """Level the world on the contacts' plane: after the initialization, before the final stage
    and for the result (False: the initializer's ground stays the world's)."""


def joint_speed(x: Tensor, fps: float) -> Tensor:
    """``x (..., T, P, 3)`` -> ``(..., T, P)`` speed (m/s) by central differences (one-sided at the ends)."""
    T = x.shape[-3]
    if T < 2:
        return torch.zeros(x.shape[:-1], dtype=x.dtype, device=x.device)
    v = torch.empty_like(x)
    v[..., 1:-1, :, :] = (x[..., 2:, :, :] - x[..., :-2, :, :]) * 0.5
    v[..., 0, :, :] = x[..., 1, :, :] - x[..., 0, :, :]
    v[..., -1, :, :] = x[..., -1, :, :] - x[..., -2, :, :]
    return v.norm(dim=-1) * float(fps)


def plane_height(plane: Tensor, xy: Tensor) -> Tensor:
    """Height of plane ``(a, b, c)`` (``z = a x + b y + c``; ``plane (..., 3)``) under ``xy (..., n, 2)`` -> ``(..., n)``."""
    return xy[..., 0] * plane[..., None, 0] + xy[..., 1] * plane[..., None, 1] + plane[..., None, 2]


def contact_labels(feet: Tensor, low: Tensor, fps: float, cfg: GroundConfig, plane: Tensor | None = None
                   ) -> Tensor:
    """``feet (T, 4, 3)`` contact joints, ``low (T, 4, 3)`` each group's lowest sole vertex ->
    ``(T, 4)`` bool: the joint slower than ``cfg.contact_speed`` and its sole point less than
    ``cfg.contact_height`` above the ground ``plane (3,)`` (``z = a x + b y + c``; None: z = 0)."""
    ground = torch.zeros(low.shape[:-1], dtype=low.dtype, device=low.device) if plane is None else \
        plane_height(plane, low.reshape(-1, 3)[:, :2]).reshape(low.shape[:-1])
    return ((low[..., 2] - ground) < cfg.contact_height) & (joint_speed(feet, fps) < cfg.contact_speed)


def _runs(contact: Tensor) -> list[tuple[int, int, int]]:
    """``contact (T, P)`` bool -> ``[(joint, first frame, end frame)]`` of every contiguous contact run."""
    c = contact.to(torch.int8).cpu()
    edge = torch.diff(torch.nn.functional.pad(c.T, (1, 1)), dim=1)  # (P, T + 1): +1 where a run starts, -1 after it
    starts, ends = (edge == 1).nonzero(), (edge == -1).nonzero()  # both sorted by joint, then frame
    return [(int(p), int(a), int(e)) for (p, a), (_, e) in zip(starts.tolist(), ends.tolist())]


def plant_points(sole: Tensor, contact: Tensor, merge_m: float = 0.1) -> tuple[Tensor, Tensor]:
    """The ground measurements of the contact runs: ``sole (T, P, 3)`` sole points, ``contact (T,
    P)`` -> ``(points (n, 3), weights (n,))``. Per run, its samples at or below the run's
    lower-third height (a planted foot touches the ground at the bottom of its run; heel strike and
    toe-off, still slow, are above it). Each PLACE a foot was planted weighs 1: runs whose median
    positions lie within ``merge_m`` of each other on the ground (a foot planted for 30 frames, or
    a noisy foot whose contact flickers on and off at one spot) share that weight, so the tilt is
    measured by how far apart the plants are, not by how long or how often they last."""
    pts, wts, centres, members = [], [], [], []
    for p, a, e in _runs(contact):
        run = sole[a:e, p]  # (n, 3)
        z = run[:, 2]
        keep = z <= torch.quantile(z.to(torch.float64), 1.0 / 3.0).to(z.dtype)
        xy = run[:, :2].median(0).values
        k = next((i for i, c in enumerate(centres) if float((c - xy).norm()) < merge_m), None)
        if k is None:
            centres.append(xy)
            k = len(centres) - 1
        members.append(k)
        pts.append(run[keep])
        wts.append(torch.full((int(keep.sum()),), 1.0 / float(keep.sum()), dtype=sole.dtype, device=sole.device))
    if not pts:
        return sole.new_zeros((0, 3)), sole.new_zeros(0)
    size = torch.bincount(torch.tensor(members), minlength=len(centres)).to(sole.dtype)
    wts = [w / size[k] for w, k in zip(wts, members)]
    return torch.cat(pts), torch.cat(wts)


def fit_ground_plane(points: Tensor, weights: Tensor, cfg: GroundConfig, iters: int = 5) -> Tensor:
    """Plane ``(a, b, c)`` (``z = a x + b y + c``) through ``points (n, 3)`` with ``weights (n,)``:
    ridge-regularized weighted least squares (slope prior ``cfg.slope_prior``, noise
    ``cfg.height_noise``), Cauchy-reweighted ``iters`` times at scale ``cfg.height_noise``."""
    p = points.to(torch.float64)
    w0 = weights.to(torch.float64)
    A = torch.stack([p[:, 0], p[:, 1], torch.ones_like(p[:, 0])], -1)  # (n, 3)
    ridge = torch.diag(torch.tensor([1.0, 1.0, 0.0], dtype=torch.float64)) * (cfg.height_noise / cfg.slope_prior) ** 2
    # the intercept's design column is not centred: centre x, y so the ridge only pulls the slope
    centre = (w0[:, None] * p[:, :2]).sum(0) / w0.sum().clamp_min(1e-12)
    A[:, :2] = A[:, :2] - centre
    w = w0.clone()
    theta = torch.zeros(3, dtype=torch.float64)
    for _ in range(iters):
        M = A.T @ (w[:, None] * A) + ridge
        theta = torch.linalg.solve(M, A.T @ (w * p[:, 2]))
        r = p[:, 2] - A @ theta
        w = w0 / (1.0 + (r / cfg.height_noise) ** 2)
    a, b, c = theta
    return torch.stack([a, b, c - a * centre[0] - b * centre[1]]).to(points.dtype)


def estimate_ground(feet: Tensor, low: Tensor, fps: float, cfg: GroundConfig) -> tuple[Tensor | None, Tensor]:
    """``feet (T, 4, 3)`` contact joints, ``low (T, 4, 3)`` their groups' lowest sole vertices ->
    ``(plane (3,) or None, contacts (T, 4) bool)`` (module docstring, step 3). None when fewer
    than ``cfg.min_runs`` contact runs were found: then the labels are against z = 0."""
    slow = joint_speed(feet, fps) < cfg.contact_speed
    if not bool(slow.any()):
        return None, torch.zeros(feet.shape[:2], dtype=torch.bool, device=feet.device)
    base = torch.quantile(low[..., 2][slow].to(torch.float64), 0.1).to(low.dtype)
    plane = torch.stack([torch.zeros_like(base), torch.zeros_like(base), base])
    contact = contact_labels(feet, low, fps, cfg, plane)
    for _ in range(cfg.rounds):
        pts, w = plant_points(low, contact)
        if float(w.sum()) < cfg.min_runs:
            return None, contact_labels(feet, low, fps, cfg)
        plane = fit_ground_plane(pts, w, cfg)
        contact = contact_labels(feet, low, fps, cfg, plane)
    return plane, contact


def level_transform(plane: Tensor, anchor_xy: Tensor) -> tuple[Tensor, Tensor]:
    """``plane (3,)``, ``anchor_xy (2,)`` -> ``(R (3, 3), t (3,))``: ``x' = R x + t`` maps the plane
    to z = 0 with its upward normal on +Z, by the smallest rotation about the plane's point under
    ``anchor_xy`` (that point goes to ``(x, y, 0)`` with the same x, y)."""
    a, b, c = plane.to(torch.float64)
    n = torch.stack([-a, -b, torch.ones_like(a)])
    n = n / n.norm()
    z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    v = torch.linalg.cross(n, z)
    s, cth = v.norm(), torch.dot(n, z)
    vx = torch.tensor([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]], dtype=torch.float64)
    R = torch.eye(3, dtype=torch.float64) + vx + (vx @ vx) * ((1 - cth) / s**2 if s > 1e-12 else 0.5)
    ax, ay = anchor_xy.to(torch.float64)
    p0 = torch.stack([ax, ay, a * ax + b * ay + c])
    t = torch.stack([ax, ay, torch.zeros_like(ax)]) - R @ p0
    return R.to(plane.dtype), t.to(plane.dtype)


def state_feet(state: State, ctx: Any) -> tuple[Tensor, Tensor]:
    """Every problem's contact joints and their groups' lowest sole vertices at its own shape:
    ``(feet (N, L, 4, 3), low (N, L, 4, 3))``; ``ctx`` an ``EnergyContext`` (body model, sole vertices)."""
    bm = ctx.body_model
    dt = bm.v_template.dtype
    with torch.no_grad():
        joints, soles, _ = bm.joints_points_rotations(state.betas[:, None].to(dt), state.global_orient.to(dt),
                                                      state.body_pose.to(dt), state.transl.to(dt), ctx.sole_ids)
        low = sole_points(soles, ctx.sole_group)
    return joints[..., list(CONTACT_INDEX), :].to(state.transl.dtype), low.to(state.transl.dtype)


def label_state(state: State, ctx: Any, cfg: GroundConfig) -> Tensor:
    """Contact labels of every problem against its own z = 0: ``(N, L, 4)`` bool (padding frames
    beyond a problem's length are not in contact)."""
    feet, low = state_feet(state, ctx)
    contacts = torch.zeros(feet.shape[:3], dtype=torch.bool, device=feet.device)
    for i, n in enumerate(state.lengths):
        contacts[i, :n] = contact_labels(feet[i, :n], low[i, :n], ctx.fps, cfg)
    return contacts


def level_state(state: State, ctx: Any, cfg: GroundConfig) -> tuple[State, dict[str, Any]]:
    """A one-problem ``state`` moved (cameras with it) so that its contacts' ground plane
    (:func:`estimate_ground`) is z = 0 with +Z up; unchanged when no plane is found or
    ``cfg.level`` is off. Returns the state and ``{"tilt_deg", "height_m", "contact_runs"}`` of the
    correction (None values without a plane)."""
    info: dict[str, Any] = {"tilt_deg": None, "height_m": None, "contact_runs": 0}
    if not cfg.level or len(state.lengths) != 1:
        return state, info
    n = state.lengths[0]
    feet, low = state_feet(state, ctx)
    feet, low = feet[0, :n], low[0, :n]
    plane, contact = estimate_ground(feet, low, ctx.fps, cfg)
    info["contact_runs"] = len(_runs(contact))
    if plane is None:
        return state, info
    R, t = level_transform(plane, low[..., :2][contact].mean(0))
    info["tilt_deg"] = float(torch.rad2deg(torch.arccos(R[2, 2].clamp(-1, 1))))
    info["height_m"] = float(plane[2])
    moved = move_state(state, R[None].to(state.transl.dtype), t[None].to(state.transl.dtype), ctx.body_model)
    return moved, info
