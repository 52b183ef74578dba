"""Motions for synthetic scenes: a built-in procedural walk, and AMASS-layout clips.

A :class:`Motion` holds SMPL parameters in a Z-up world (numpy, float64). The body's own frame
is Y-up facing +Z with its left on +X, so every root orientation includes the change of axes
``BODY_TO_WORLD`` (body +Y -> world +Z, body +Z -> world +Y, body +X -> world -X), followed by a
rotation about the world Z axis by the walking heading.

- :func:`builtin_motion`: a few seconds of walking along a curved path and turning, with a gait
  cycle on hips, knees, ankles, shoulders and elbows (no mocap needed).
- :func:`load_amass_motion`: an AMASS-layout ``.npz`` (``poses``, ``trans``, ``betas``,
  ``mocap_framerate``), validated and resampled (slerp) to the scene's frame rate.
- :func:`ground_motion`: puts the feet on z = 0 using the body model's mesh.
- :func:`canonicalize_motion_params`: expresses the motion in the DESIGN.md ground frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot

# Columns: world images of the body's X (left), Y (up), Z (forward) axes at heading 0 (+Y forward).
BODY_TO_WORLD = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])

AMASS_KEYS = ("poses", "trans", "betas", "mocap_framerate")


@dataclass
class Motion:
    """SMPL parameters of one person over T frames in a Z-up world (numpy float64)."""

    betas: np.ndarray
    """(10,) shape coefficients."""
    global_orient: np.ndarray
    """(T, 3) root orientation, axis-angle, body frame -> world."""
    body_pose: np.ndarray
    """(T, 63) 21 body joints, axis-angle, each relative to its parent."""
    transl: np.ndarray
    """(T, 3) SMPL translation, world metres."""
    fps: float
    """Frames per second."""

    @property
    def num_frames(self) -> int:
        return int(self.transl.shape[0])

    def slice(self, start: int, stop: int) -> "Motion":
        """Frames ``start:stop``."""
        return replace(self, global_orient=self.global_orient[start:stop],
                       body_pose=self.body_pose[start:stop], transl=self.transl[start:stop])


def _aa(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> axis-angle (..., 3), numpy float64."""
    return rot.matrix_to_axis_angle(torch.as_tensor(R, dtype=torch.float64)).numpy()


def _mat(aa: np.ndarray) -> np.ndarray:
    """Axis-angle (..., 3) -> rotation matrices (..., 3, 3), numpy float64."""
    return rot.axis_angle_to_matrix(torch.as_tensor(aa, dtype=torch.float64)).numpy()


def _rx(a: np.ndarray) -> np.ndarray:
    return _mat(np.stack([a, 0 * a, 0 * a], -1))


def _ry(a: np.ndarray) -> np.ndarray:
    return _mat(np.stack([0 * a, a, 0 * a], -1))


def _rz(a: np.ndarray) -> np.ndarray:
    return _mat(np.stack([0 * a, 0 * a, a], -1))


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def builtin_motion(num_frames: int = 150, fps: float = 30.0, rng: np.random.Generator | None = None,
                   speed: float = 1.2, turn_deg: float = 150.0, stride_hz: float = 0.9,
                   start_xy: tuple[float, float] = (0.0, 0.0), heading0: float = 0.0) -> Motion:
    """Procedural walking with a turn, as SMPL parameters (transl z = 0: ground it afterwards).

    The subject walks at ``speed`` m/s starting at ``start_xy`` facing ``heading0`` (rad about
    world Z; 0 = +Y), turns by ``turn_deg`` degrees (positive = to its left) smoothly during the
    middle of the clip, with a gait cycle of ``stride_hz`` strides per second. ``rng`` (when
    given) varies speed, turn, stride frequency and gait phase by a few percent so that two
    people of one scene differ; ``None`` gives the nominal motion.

    Returns a :class:`Motion` with T = ``num_frames``, betas = 0.
    """
    if num_frames < 1 or not fps > 0:
        raise ValueError(f"need num_frames >= 1 and fps > 0 (got {num_frames}, {fps})")
    phase0 = 0.0
    if rng is not None:
        speed *= rng.uniform(0.9, 1.1)
        turn_deg *= rng.uniform(0.8, 1.2) * rng.choice([-1.0, 1.0])
        stride_hz *= rng.uniform(0.93, 1.07)
        phase0 = rng.uniform(0.0, 2 * math.pi)
    t = np.arange(num_frames) / fps
    duration = max(num_frames / fps, 1e-6)
    # Heading: straight, smooth turn over the middle 45% of the clip, straight again.
    u = (t / duration - 0.3) / 0.45
    heading = heading0 + math.radians(turn_deg) * _smoothstep(u)
    # Speed ramps up over the first half second (starting from a slow walk, not from rest).
    v = speed * (0.6 + 0.4 * _smoothstep(t / 0.5))
    vel = np.stack([-np.sin(heading), np.cos(heading)], -1) * v[:, None]  # forward = Rz(h) @ +Y
    xy = np.asarray(start_xy, dtype=np.float64) + np.concatenate(
        [np.zeros((1, 2)), np.cumsum(0.5 * (vel[1:] + vel[:-1]) / fps, axis=0)], 0)
    phi = 2 * math.pi * stride_hz * t + phase0  # gait phase: left leg forward at sin(phi) = 1
    s, c = np.sin(phi), np.cos(phi)

    pose = np.zeros((num_frames, 21, 3, 3))
    pose[:] = np.eye(3)
    deg = math.radians
    # Legs (rotation about body X: negative = hip flexion / thigh forward, positive = knee flexion).
    for side, sgn in (("l", 1.0), ("r", -1.0)):
        ss = sgn * s  # this leg's swing: +1 fully forward
        cc = sgn * c
        hip = deg(8.0) + deg(22.0) * ss
        knee = deg(5.0) + deg(55.0) * np.clip(np.sin(phi + (0.0 if sgn > 0 else math.pi) + 1.9), 0, None) ** 2
        ankle = deg(8.0) * cc - deg(4.0)
        j_hip, j_knee, j_ankle = (1, 4, 7) if side == "l" else (2, 5, 8)
        pose[:, j_hip - 1] = _rx(-hip)
        pose[:, j_knee - 1] = _rx(knee)
        pose[:, j_ankle - 1] = _rx(ankle)
    # Pelvis yaw follows the forward leg; the spine counter-rotates; a little forward lean.
    pelvis_yaw = -deg(5.0) * s  # about world Z: left hip forward when the left leg is
    pose[:, 3 - 1] = _ry(-0.4 * pelvis_yaw) @ _rx(np.full(num_frames, deg(3.0)))
    pose[:, 6 - 1] = _ry(-0.4 * pelvis_yaw)
    pose[:, 9 - 1] = _ry(-0.3 * pelvis_yaw)
    pose[:, 15 - 1] = _rx(np.full(num_frames, deg(-4.0)))  # head level
    # Arms: lowered from the T-pose (about body Z), swinging opposite to the same-side leg.
    arm_down = deg(72.0)
    for j_sh, j_el, sgn in ((16, 18, 1.0), (17, 19, -1.0)):
        forward = -sgn * deg(18.0) * s  # left arm forward when the left leg is back
        lower = _rz(np.full(num_frames, -sgn * arm_down))
        pose[:, j_sh - 1] = _rx(-forward) @ lower
        elbow = deg(18.0) + deg(10.0) * np.clip(-sgn * s, 0, None)
        pose[:, j_el - 1] = _ry(-sgn * elbow)

    root = _rz(heading + pelvis_yaw) @ BODY_TO_WORLD @ _rz(deg(2.0) * c)  # heading, yaw, roll
    transl = np.concatenate([xy, np.zeros((num_frames, 1))], -1)
    return Motion(betas=np.zeros(10), global_orient=_aa(root), body_pose=_aa(pose).reshape(num_frames, 63),
                  transl=transl, fps=float(fps))


def _slerp_aa(aa: np.ndarray, idx0: np.ndarray, idx1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Slerp between axis-angle rows ``aa[idx0]`` and ``aa[idx1]`` with weights ``w`` (N,)."""
    q = rot.axis_angle_to_quaternion(torch.as_tensor(aa, dtype=torch.float64)).numpy()
    q0, q1 = q[idx0], q[idx1]
    dot = (q0 * q1).sum(-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot).clip(max=1.0)
    theta = np.arccos(dot)
    sin_t = np.sin(theta)
    ww = w.reshape((-1,) + (1,) * (q.ndim - 1))
    small = sin_t < 1e-6
    a = np.where(small, 1.0 - ww, np.sin((1.0 - ww) * theta) / np.where(small, 1.0, sin_t))
    b = np.where(small, ww, np.sin(ww * theta) / np.where(small, 1.0, sin_t))
    qi = a * q0 + b * q1
    return rot.quaternion_to_axis_angle(torch.as_tensor(qi)).numpy()


def resample_motion(motion: Motion, fps: float) -> Motion:
    """Resample to ``fps`` over the clip's duration: slerp rotations, linear translation."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if abs(motion.fps - fps) < 1e-9:
        return motion
    n_src = motion.num_frames
    n_out = max(1, int(math.floor((n_src - 1) * fps / motion.fps + 1e-9)) + 1)
    src = np.arange(n_out) * motion.fps / fps
    i0 = np.clip(np.floor(src).astype(int), 0, n_src - 1)
    i1 = np.clip(i0 + 1, 0, n_src - 1)
    w = src - i0
    go = _slerp_aa(motion.global_orient, i0, i1, w)
    bp = _slerp_aa(motion.body_pose.reshape(n_src, 21, 3), i0, i1, w).reshape(n_out, 63)
    tr = motion.transl[i0] * (1 - w)[:, None] + motion.transl[i1] * w[:, None]
    return Motion(betas=motion.betas, global_orient=go, body_pose=bp, transl=tr, fps=float(fps))


def load_amass_motion(path: str | Path, fps: float | None = None) -> Motion:
    """Read an AMASS-layout ``.npz`` and resample it to ``fps`` (None: keep its own rate).

    Keys: ``poses`` (N, 72 | 156 | >= 66) axis-angle (root, 21 body joints, then hands),
    ``trans`` (N, 3), ``betas`` (>= 1; the first 10 are used, zero-padded),
    ``mocap_framerate`` > 0. Any problem is an InputError naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "motion file not found")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file is bad input
        raise InputError(path, f"cannot read as .npz: {e}") from None
    with data:
        missing = [k for k in AMASS_KEYS if k not in data.files]
        if missing:
            raise InputError(path, f"not an AMASS-layout motion: missing key(s) {missing} "
                                   f"(needs {', '.join(AMASS_KEYS)})")
        try:
            poses = np.asarray(data["poses"], dtype=np.float64)
            trans = np.asarray(data["trans"], dtype=np.float64)
            betas = np.asarray(data["betas"], dtype=np.float64).reshape(-1)
            rate = np.asarray(data["mocap_framerate"], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as e:
            raise InputError(path, f"non-numeric AMASS arrays: {e}") from None
    if rate.size != 1 or not np.isfinite(rate[0]) or rate[0] <= 0:
        raise InputError(path, f"mocap_framerate must be one positive number, got {rate.tolist()}")
    if poses.ndim != 2 or poses.shape[1] < 66 or poses.shape[1] % 3 != 0:
        raise InputError(path, f"poses must be (N, 72) or (N, 156) axis-angle, got {poses.shape}")
    if poses.shape[0] < 1:
        raise InputError(path, "poses has no frames")
    if trans.shape != (poses.shape[0], 3):
        raise InputError(path, f"trans must be ({poses.shape[0]}, 3) to match poses, got {trans.shape}")
    if betas.size < 1:
        raise InputError(path, "betas is empty")
    for name, arr in (("poses", poses), ("trans", trans), ("betas", betas)):
        if not np.isfinite(arr).all():
            raise InputError(path, f"{name} has NaN or infinite values")
    b10 = np.zeros(10)
    b10[: min(10, betas.size)] = betas[:10]
    motion = Motion(betas=b10, global_orient=poses[:, :3].copy(), body_pose=poses[:, 3:66].copy(),
                    transl=trans.copy(), fps=float(rate[0]))
    return motion if fps is None else resample_motion(motion, fps)


def pose_body(body_model, motion: Motion, return_vertices: bool):
    """Run the body model over the motion (float32). Returns its BodyOutput."""
    T = motion.num_frames
    f32 = torch.float32
    with torch.no_grad():
        return body_model(
            betas=torch.as_tensor(motion.betas, dtype=f32).expand(T, -1),
            global_orient=rot.axis_angle_to_matrix(torch.as_tensor(motion.global_orient, dtype=f32)),
            body_pose=rot.axis_angle_to_matrix(torch.as_tensor(motion.body_pose, dtype=f32).reshape(T, 21, 3)),
            transl=torch.as_tensor(motion.transl, dtype=f32),
            return_vertices=return_vertices,
        )


def ground_motion(motion: Motion, body_model, per_frame: bool) -> Motion:
    """Shift the motion vertically so its lowest mesh vertex touches z = 0.

    ``per_frame=True`` (the procedural walk): every frame's lowest vertex on the ground, which
    gives the natural vertical bob of the pelvis. ``False`` (mocap): one constant shift so the
    lowest vertex over the whole clip is on the ground (jumps stay jumps).
    """
    out = pose_body(body_model, motion, return_vertices=True)
    low = out.vertices[..., 2].amin(-1).double().numpy()  # (T,)
    dz = -low if per_frame else np.full_like(low, -low.min())
    transl = motion.transl.copy()
    transl[:, 2] += dz
    return replace(motion, transl=transl)


def canonicalize_motion_params(motion: Motion, body_model) -> tuple[Motion, np.ndarray, np.ndarray]:
    """Express the motion in the ground frame of its first frame (DESIGN.md world).

    Returns ``(motion_can, R (3, 3), t (3,))`` with ``x_can = R @ x_w + t``: origin under frame
    0's pelvis, its forward on +Y. SMPL rotates about the pelvis, so the translation maps as
    ``transl' = R (transl + j0) + t - j0`` with ``j0`` the rest pelvis of the betas.
    """
    from smartmocap.geometry.canonical import canonical_transform

    first = motion.slice(0, 1)
    out = pose_body(body_model, first, return_vertices=False)
    pelvis0 = out.joints[0, 0].double()
    R_root0 = rot.axis_angle_to_matrix(torch.as_tensor(first.global_orient[0], dtype=torch.float64))
    R, t = canonical_transform(R_root0, pelvis0)
    R, t = R.numpy(), t.numpy()
    with torch.no_grad():
        j0 = body_model.rest_joints(torch.as_tensor(motion.betas, dtype=torch.float32))[0].double().numpy()
    go = _aa(R @ _mat(motion.global_orient))
    transl = (motion.transl + j0) @ R.T + t - j0
    return replace(motion, global_orient=go, transl=transl), R, t
