"""Evaluation pieces of the priors: ranking scores, motion and pose corruptions, plausibility
statistics, denoising with a prior energy, and a linear (PCA) motion code as a baseline.

Used by ``benchmarks/priors.py`` and meant for the fitter's tests. All functions are pure
(inputs are never modified), randomness comes from a passed ``torch.Generator``, and tensors
take any leading batch dims ``...`` unless a shape says otherwise.

Motion corruptions act on a motion's joint positions ``joints (..., T, J, 3)`` (metres, Z up)
and, where they change time, on its global joint orientations ``R (..., T, J, 3, 3)``; the
caller canonicalizes the result and builds features the way the training windows are built
(:func:`window_features`). Definitions:

- :func:`jitter`: i.i.d. Gaussian noise of standard deviation ``sigma`` on every coordinate of
  every joint in every frame (rotations unchanged).
- :func:`slide`: every joint moves by ``velocity * k / fps`` at frame ``k`` (frame 0 unchanged):
  the whole body glides over the ground while the limbs move as before.
- :func:`lift`: every joint raised by ``dz`` (negative: sunk into the ground).
- :func:`freeze`: frames ``start .. start + length - 1`` all show frame ``start``; frame
  ``start + length`` onwards is the original motion (so it jumps back to where it would have
  been).
- :func:`speed_indices`: the frames of a window played ``factor`` times too fast, frame ``k``
  being the clip's frame ``start + factor * k``.

Pose corruptions act on SMPL body poses ``body_pose (..., 21, 3)`` (axis-angle, local, the
21 joints after the pelvis, ``smartmocap.body.skeleton`` order minus one). Joint axes of the
stand-in (body frame Y up, facing +Z, left on +X, checked by posing): the knees flex about +X
(+X moves the ankle backwards), the left elbow flexes about -Y and the right elbow about +Y
(the forearm comes forward). :func:`hyperextend` sets a joint's rotation to ``deg`` the other
way from the rest pose (the stand-in's rest knee is flexed ~7 deg, so a 30 deg knee
hyperextension leaves the leg ~23 deg past straight; real clips stay within ~4 deg of rest).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from smartmocap.body.motion import features_to_positions, motion_features
from smartmocap.body.skeleton import BODY_PARENTS, FOOT_JOINTS, JOINT_INDEX
from smartmocap.geometry.canonical import canonicalize_motion
from smartmocap.geometry.rotations import matrix_to_axis_angle, matrix_to_rot6d, random_rotation, rot6d_to_matrix

FPS = 30.0

# ---------------------------------------------------------------------------------------------
# Ranking scores
# ---------------------------------------------------------------------------------------------


def roc_auc(negatives: Tensor, positives: Tensor) -> float:
    """Area under the ROC curve of scores where positives should score HIGHER.

    ``negatives (N,)``, ``positives (M,)`` -> P(positive > negative) + 0.5 P(tie), the
    Mann-Whitney U statistic over ``N * M`` (average ranks for ties). Non-finite scores are
    dropped; NaN when either side is empty.
    """
    neg = negatives.detach().double().reshape(-1)
    pos = positives.detach().double().reshape(-1)
    neg, pos = neg[torch.isfinite(neg)], pos[torch.isfinite(pos)]
    n, m = neg.numel(), pos.numel()
    if n == 0 or m == 0:
        return float("nan")
    allv = torch.cat([neg, pos])
    order = torch.argsort(allv, stable=True)
    sorted_v = allv[order]
    ranks = torch.empty_like(allv)
    # average ranks of tied groups (1-based)
    uniq, inverse, counts = torch.unique_consecutive(sorted_v, return_inverse=True, return_counts=True)
    ends = torch.cumsum(counts, 0).double()
    avg = ends - (counts.double() - 1) / 2.0
    ranks[order] = avg[inverse]
    u = ranks[n:].sum() - m * (m + 1) / 2.0
    return float(u / (n * m))


def paired_share(real: Tensor, corrupted: Tensor) -> float:
    """Share of pairs whose corrupted copy scores higher: mean of ``[c > r] + 0.5 [c == r]``.

    ``real (N,)``, ``corrupted (N,)``, pair ``i`` = a window and its own corrupted copy; pairs
    with a non-finite score are dropped (NaN when none is left).
    """
    r = real.detach().double().reshape(-1)
    c = corrupted.detach().double().reshape(-1)
    if r.shape != c.shape:
        raise ValueError(f"real and corrupted must pair up; got {tuple(r.shape)} and {tuple(c.shape)}")
    ok = torch.isfinite(r) & torch.isfinite(c)
    if not bool(ok.any()):
        return float("nan")
    r, c = r[ok], c[ok]
    return float(((c > r).double() + 0.5 * (c == r).double()).mean())


# ---------------------------------------------------------------------------------------------
# Motion corruptions
# ---------------------------------------------------------------------------------------------


def jitter(joints: Tensor, sigma: float, generator: torch.Generator) -> Tensor:
    """Gaussian noise of std ``sigma`` (m) per coordinate. ``(..., T, J, 3) -> (..., T, J, 3)``."""
    noise = torch.randn(joints.shape, generator=generator, dtype=joints.dtype)
    return joints + sigma * noise.to(joints.device)


def slide(joints: Tensor, velocity: Tensor, fps: float = FPS) -> Tensor:
    """The whole body gliding at ``velocity`` (m/s). ``joints (..., T, J, 3)``, ``velocity (..., 3)``
    or ``(3,)`` -> ``joints + velocity * k / fps`` at frame ``k``."""
    T = joints.shape[-3]
    t = torch.arange(T, dtype=joints.dtype, device=joints.device) / fps  # (T,)
    v = velocity.to(joints)
    return joints + t[:, None, None] * v[..., None, None, :]


def horizontal_directions(n: int, generator: torch.Generator, dtype: torch.dtype = torch.float32) -> Tensor:
    """``n`` unit ground directions with uniformly random heading. ``-> (n, 3)``, z = 0."""
    a = torch.rand(n, generator=generator, dtype=torch.float64) * (2 * math.pi)
    return torch.stack([a.cos(), a.sin(), torch.zeros_like(a)], -1).to(dtype)


def lift(joints: Tensor, dz: float) -> Tensor:
    """Every joint raised by ``dz`` (m; negative sinks). ``(..., T, J, 3) -> (..., T, J, 3)``."""
    offset = torch.zeros(3, dtype=joints.dtype, device=joints.device)
    offset[2] = dz
    return joints + offset


def freeze_indices(T: int, start: int, length: int) -> Tensor:
    """Frame indices of a freeze: ``[0, .., start, start, .. (length times), start + length, ..]``.

    ``-> (T,)`` long; ``start + length <= T`` is required."""
    if not (0 <= start and length >= 1 and start + length <= T):
        raise ValueError(f"freeze of {length} frames from {start} does not fit {T} frames")
    idx = torch.arange(T)
    idx[start:start + length] = start
    return idx


def freeze(x: Tensor, start: int, length: int, time_dim: int) -> Tensor:
    """Hold frame ``start`` for ``length`` frames along ``time_dim``; the rest unchanged.

    E.g. joints ``(..., T, J, 3)`` with ``time_dim=-3``, rotations ``(..., T, J, 3, 3)`` with
    ``time_dim=-4``.
    """
    idx = freeze_indices(x.shape[time_dim], start, length).to(x.device)
    return x.index_select(time_dim, idx)


def speed_indices(start: int, window: int, factor: int) -> Tensor:
    """Clip frames of a window played ``factor`` times too fast: ``start + factor * k``, ``(window,)``."""
    if factor < 1:
        raise ValueError(f"factor must be a positive integer, got {factor}")
    return start + factor * torch.arange(window)


def window_features(joints: Tensor, R_global: Tensor) -> Tensor:
    """Features of a window as the training windows are built: canonicalized at frame 0, then
    ``[6D, position]`` per joint. ``joints (..., T, 22, 3)``, ``R_global (..., T, 22, 3, 3)``
    -> ``x (..., T, 22, 9)``."""
    j, R, _ = canonicalize_motion(joints, R_global)
    return motion_features(R, j)


@dataclass
class MotionCorruption:
    """The corruptions of :func:`clip_windows`, with the benchmark's default sizes."""

    jitter_m: float = 0.02
    """``"jitter"``: Gaussian noise std per coordinate (m)."""
    slide_m_s: float = 1.0
    """``"slide"``: gliding speed (m/s), heading uniformly random per window."""
    float_m: float = 0.10
    """``"float"``: height added to every joint (m)."""
    sink_m: float = 0.05
    """``"sink"``: depth every joint is lowered by (m)."""
    fast_factor: int = 3
    """``"fast"``: the window plays the clip this many times too fast."""
    freeze_start: int = 7
    """``"freeze"``: first frozen frame in the window."""
    freeze_frames: int = 10
    """``"freeze"``: frames holding frame ``freeze_start`` (the motion then continues as it was)."""


MOTION_CORRUPTIONS: tuple[str, ...] = ("jitter", "slide", "float", "sink", "fast", "freeze")


def clip_windows(joints: Tensor, R_global: Tensor, starts: Tensor, window: int = 25,
                 corruption: str | None = None, generator: torch.Generator | None = None,
                 sizes: MotionCorruption | None = None, fps: float = FPS) -> tuple[Tensor, Tensor]:
    """Feature windows of one clip, real or corrupted (see the module docstring).

    ``joints (N, 22, 3)``, ``R_global (N, 22, 3, 3)``: the clip's world motion; ``starts (W,)``
    window starts (``start + window <= N``); ``corruption``: None (real) or one of
    :data:`MOTION_CORRUPTIONS`; ``generator``: for ``"jitter"`` and ``"slide"``.
    -> ``x (W, window, 22, 9)`` canonical features, ``kept (W,)`` bool. Only ``"fast"`` can drop
    windows: its window spans ``factor * (window - 1) + 1`` clip frames from the same start, or
    from the last start that fits when the clip ends sooner; clips shorter than that keep none.
    """
    s = sizes or MotionCorruption()
    N = joints.shape[0]
    starts = starts.long()
    kept = torch.ones(starts.shape[0], dtype=torch.bool)
    if corruption == "fast":
        span = s.fast_factor * (window - 1) + 1
        if N < span:
            return joints.new_zeros((0, window, joints.shape[1], 9)), torch.zeros_like(kept)
        idx = torch.clamp(starts, max=N - span)[:, None] + s.fast_factor * torch.arange(window)[None]
    else:
        idx = starts[:, None] + torch.arange(window)[None]  # (W, T)
    J, R = joints[idx], R_global[idx]  # (W, T, 22, 3), (W, T, 22, 3, 3)
    if corruption is None or corruption == "fast":
        pass
    elif corruption == "jitter":
        J = jitter(J, s.jitter_m, _need(generator, corruption))
    elif corruption == "slide":
        d = horizontal_directions(J.shape[0], _need(generator, corruption), J.dtype)
        J = slide(J, s.slide_m_s * d, fps)
    elif corruption == "float":
        J = lift(J, s.float_m)
    elif corruption == "sink":
        J = lift(J, -s.sink_m)
    elif corruption == "freeze":
        J = freeze(J, s.freeze_start, s.freeze_frames, time_dim=-3)
        R = freeze(R, s.freeze_start, s.freeze_frames, time_dim=-4)
    else:
        raise ValueError(f"unknown corruption {corruption!r}; expected one of {MOTION_CORRUPTIONS}")
    return window_features(J, R), kept


def _need(generator: torch.Generator | None, what: str) -> torch.Generator:
    if generator is None:
        raise ValueError(f"corruption {what!r} needs a generator")
    return generator


# ---------------------------------------------------------------------------------------------
# Pose corruptions (SMPL body_pose, 21 joints after the pelvis)
# ---------------------------------------------------------------------------------------------

FLEX_AXIS: dict[str, tuple[float, float, float]] = {
    "left_knee": (1.0, 0.0, 0.0), "right_knee": (1.0, 0.0, 0.0),
    "left_elbow": (0.0, -1.0, 0.0), "right_elbow": (0.0, 1.0, 0.0),
}
"""Unit axis (local frame) about which a positive angle FLEXES the joint (stand-in, checked by
posing: the knee moves the ankle backwards, the elbow the wrist forwards)."""


def hyperextend(body_pose: Tensor, joint: str, deg: float = 30.0) -> Tensor:
    """``body_pose (..., 21, 3)`` with ``joint``'s rotation set to ``deg`` degrees of extension
    beyond the rest pose (a rotation of ``-deg`` about its flexion axis :data:`FLEX_AXIS`), the
    other joints unchanged."""
    out = body_pose.clone()
    axis = torch.tensor(FLEX_AXIS[joint], dtype=body_pose.dtype, device=body_pose.device)
    out[..., JOINT_INDEX[joint] - 1, :] = -math.radians(deg) * axis
    return out


def random_joint_rotation(body_pose: Tensor, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """One joint per pose (uniformly among the 21) set to a uniformly random rotation.

    ``body_pose (N, 21, 3)`` -> ``(corrupted (N, 21, 3), joint (N,) long``, index into the 21)."""
    N, J = body_pose.shape[0], body_pose.shape[1]
    joint = torch.randint(0, J, (N,), generator=generator)
    R = random_rotation((N,), generator, dtype=torch.float64)
    out = body_pose.clone()
    out[torch.arange(N), joint] = matrix_to_axis_angle(R).to(body_pose)
    return out, joint


# ---------------------------------------------------------------------------------------------
# Plausibility statistics
# ---------------------------------------------------------------------------------------------


def foot_levels(x_real: Tensor) -> Tensor:
    """Typical ground height of each foot joint (ankles, toes; its 5th height percentile) in real
    windows ``x_real (W, T, 22, 9)``. ``-> (4,)``."""
    z = features_to_positions(x_real)[..., list(FOOT_JOINTS), 2].reshape(-1, len(FOOT_JOINTS))
    return torch.quantile(z.double(), 0.05, dim=0).to(x_real.dtype)


def bone_lengths(joints: Tensor) -> Tensor:
    """Lengths of the 21 bones (joint to parent). ``(..., J>=22, 3) -> (..., 21)``."""
    child = list(range(1, len(BODY_PARENTS)))
    parent = [BODY_PARENTS[c] for c in child]
    return (joints[..., child, :] - joints[..., parent, :]).norm(dim=-1)


def plausibility(x: Tensor, levels: Tensor, fps: float = FPS, contact_cm: float = 3.0) -> dict[str, float]:
    """Physical statistics of motions ``x (W, T, 22, 9)`` against foot ``levels (4,)``.

    Penetration: a frame whose lowest foot joint is more than 1 cm below its level (share in %,
    mean depth in cm); contact: a foot joint within ``contact_cm`` of its level; skate: mean
    horizontal speed (cm/s) of foot joints in contact in two consecutive frames; acceleration:
    mean norm of the second difference of every joint (m/s^2); bone spread: per window the std
    over frames of each bone's length, averaged over bones and windows (cm; 0 for a rigid
    skeleton); root travel and height (cm).
    """
    p = features_to_positions(x).double()
    levels = levels.double()
    feet = p[..., list(FOOT_JOINTS), :]  # (W, T, 4, 3)
    depth = (levels - feet[..., 2]).clamp_min(0)
    pen_frame = depth.amax(-1)  # (W, T)
    below = pen_frame > 0.01
    contact = feet[..., 2] < levels + contact_cm / 100.0  # (W, T, 4)
    v_xy = (feet[:, 1:, :, :2] - feet[:, :-1, :, :2]).norm(dim=-1) * fps
    c = contact[:, 1:] & contact[:, :-1]
    skate = float((v_xy * c).sum() / c.sum().clamp_min(1)) * 100.0
    acc = (p[:, 2:] - 2 * p[:, 1:-1] + p[:, :-2]).norm(dim=-1) * fps * fps
    bones = bone_lengths(p)  # (W, T, 21)
    root = p[..., 0, :]
    return {
        "penetration_frames_pct": float(below.double().mean()) * 100.0,
        "penetration_depth_cm": float(pen_frame[below].mean()) * 100.0 if bool(below.any()) else 0.0,
        "foot_contact_pct": float(contact.double().mean()) * 100.0,
        "skate_cm_s": skate,
        "accel_m_s2": float(acc.mean()),
        "bone_spread_cm": float(bones.std(dim=1).mean()) * 100.0,
        "root_travel_cm": float((root[:, -1, :2] - root[:, 0, :2]).norm(dim=-1).mean()) * 100.0,
        "root_height_cm": float(root[..., 2].mean()) * 100.0,
    }


def mpjpe_cm(a: Tensor, b: Tensor) -> Tensor:
    """Mean joint position error per window (cm). ``(..., T, J, 3)`` x2 -> ``(...,)``."""
    return (a - b).norm(dim=-1).mean((-1, -2)) * 100.0


# ---------------------------------------------------------------------------------------------
# Denoising with a prior energy
# ---------------------------------------------------------------------------------------------

EnergyFn = Callable[[Tensor], Tensor]
"""``x (B, T, 22, 9)`` raw features -> ``(B,)`` energy, differentiable."""


@dataclass
class DenoiseResult:
    """Output of :func:`denoise_features` / :func:`denoise_parameters`."""

    joints: Tensor
    """(B, T, 22, 3) denoised joint positions (detached), in the frame of the targets."""
    features: Tensor
    """(B, T, 22, 9) denoised features (detached): canonical for the parameter mode, as
    optimized for the feature mode."""
    loss: Tensor
    """(steps,) total loss (data + prior) per Adam step, summed over windows."""


def denoise_features(x_noisy: Tensor, energy: EnergyFn, weight: float | Tensor, sigma: float = 0.03,
                     steps: int = 100, lr: float = 0.01) -> DenoiseResult:
    """Minimize ``sum ||p - p_noisy||^2 / sigma^2 + weight * E(x)`` over the features ``x``.

    ``x_noisy (B, T, 22, 9)`` (start point and data term on its positions ``p_noisy``), Adam
    (``lr``) for ``steps`` steps; rotations move only through the prior. ``weight``: a number or
    one per window ``(B,)`` (windows are independent, so a batch can try a grid of weights).
    """
    p_noisy = features_to_positions(x_noisy).detach()
    x = x_noisy.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([x], lr=lr)
    losses = []
    for _ in range(steps):
        opt.zero_grad()
        data = ((features_to_positions(x) - p_noisy) ** 2).sum((-1, -2, -3)) / sigma ** 2
        loss = (data + weight * energy(x)).sum()
        loss.backward()
        opt.step()
        losses.append(loss.detach())
    xf = x.detach()
    return DenoiseResult(features_to_positions(xf).clone(), xf, torch.stack(losses))


def denoise_parameters(body_model, global_orient: Tensor, body_pose: Tensor, transl: Tensor,
                       joints_noisy: Tensor, energy: EnergyFn, weight: float | Tensor, sigma: float = 0.03,
                       steps: int = 100, lr: float = 0.01) -> DenoiseResult:
    """The same objective over a motion's parameters, posed by the body model (mean shape).

    Start ``global_orient (B, T, 3, 3)``, ``body_pose (B, T, 21, 3, 3)``, ``transl (B, T, 3)``;
    data ``joints_noisy (B, T, 22, 3)``. Optimized: every joint's local rotation as 6D (root
    included) and the root translation; the prior sees the canonicalized features
    (:func:`smartmocap.body.motion.smpl_motion_features`), the data term the posed joints.
    ``weight``: a number or one per window ``(B,)``.
    """
    B, T = transl.shape[:2]
    r6 = matrix_to_rot6d(torch.cat([global_orient[..., None, :, :], body_pose], -3)).detach().clone()
    r6.requires_grad_(True)
    tr = transl.detach().clone().requires_grad_(True)
    betas = torch.zeros(B, T, int(getattr(body_model, "num_betas", 10)), dtype=transl.dtype)
    opt = torch.optim.Adam([r6, tr], lr=lr)
    losses = []

    def pose() -> tuple[Tensor, Tensor]:
        R = rot6d_to_matrix(r6)
        out = body_model(betas, R[..., 0, :, :], R[..., 1:, :, :], tr, return_vertices=False)
        return out.joints[..., :22, :], out.R_global[..., :22, :, :]

    for _ in range(steps):
        opt.zero_grad()
        j, Rg = pose()
        data = ((j - joints_noisy) ** 2).sum((-1, -2, -3)) / sigma ** 2
        loss = (data + weight * energy(window_features(j, Rg))).sum()
        loss.backward()
        opt.step()
        losses.append(loss.detach())
    with torch.no_grad():
        j, Rg = pose()
        x = window_features(j, Rg)
    return DenoiseResult(j.detach(), x.detach(), torch.stack(losses))


# ---------------------------------------------------------------------------------------------
# PCA code of motion windows (a linear baseline of the motion VAE)
# ---------------------------------------------------------------------------------------------

PCA_ENERGY_KINDS: tuple[str, ...] = ("code", "rec", "rec_code")


@dataclass
class PCACode:
    """A linear code of z-normalized windows: ``xn = (x - mean) / std``, ``c = V xn``."""

    mean: Tensor
    """(T * F,) feature mean of the training windows."""
    std: Tensor
    """(T * F,) feature std (clamped at 1e-4)."""
    components: Tensor
    """(k, T * F) orthonormal principal directions."""
    variances: Tensor
    """(k,) variance of the training codes along each direction."""
    frames: int
    """T, frames per window."""

    @classmethod
    def fit(cls, x: Tensor, k: int) -> "PCACode":
        """Fit on windows ``x (W, T, 22, 9)`` or ``(W, T, 198)``; ``k <= min(W, T * F)``."""
        X = x.reshape(x.shape[0], -1).double()
        mean, std = X.mean(0), X.std(0).clamp_min(1e-4)
        Z = (X - mean) / std
        _, S, Vh = torch.linalg.svd(Z, full_matrices=False)
        k = min(k, Vh.shape[0])
        var = (S[:k] ** 2) / max(X.shape[0] - 1, 1)
        return cls(mean.float(), std.float(), Vh[:k].float().contiguous(), var.float().clamp_min(1e-8),
                   int(x.shape[1]))

    def truncated(self, k: int) -> "PCACode":
        """The code of the first ``k`` directions (those of a fit with ``k`` components)."""
        return PCACode(self.mean, self.std, self.components[:k], self.variances[:k], self.frames)

    def _z(self, x: Tensor) -> Tensor:
        flat = x.reshape(x.shape[:-3] + (-1,)) if x.shape[-1] == 9 else x.reshape(x.shape[:-2] + (-1,))
        return (flat - self.mean.to(flat)) / self.std.to(flat)

    def reconstruct(self, x: Tensor) -> Tensor:
        """Projection on the code. ``(..., T, 22, 9) -> (..., T, 22, 9)``."""
        z = self._z(x)
        V = self.components.to(z)
        rec = (z @ V.T) @ V * self.std.to(z) + self.mean.to(z)
        return rec.reshape(x.shape)

    def energy(self, x: Tensor, kind: str = "rec_code") -> Tensor:
        """``x (..., T, 22, 9)`` -> ``(...,)``: ``"code"`` = mean over the k dims of the whitened
        code ``c_i^2 / var_i``; ``"rec"`` = mean squared residual of the normalized features off the
        code's subspace; ``"rec_code"`` = their sum. Differentiable."""
        z = self._z(x)
        V = self.components.to(z)
        c = z @ V.T
        code = (c * c / self.variances.to(z)).mean(-1)
        res = ((z - c @ V) ** 2).mean(-1)
        if kind == "code":
            return code
        if kind == "rec":
            return res
        if kind == "rec_code":
            return res + code
        raise ValueError(f"unknown PCA energy kind {kind!r}; expected one of {PCA_ENERGY_KINDS}")
