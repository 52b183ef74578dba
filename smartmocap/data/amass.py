"""AMASS clips: read, preprocess (HuMoR-style), write; shared resampling and floor helpers.

AMASS layout (``.npz``): ``poses`` (N, 156) SMPL+H or (N, 72) SMPL axis-angle (also read: (N, 66)
body only, (N, 165) SMPL-X; only the first 66 values, root + 21 body joints, are kept), ``trans`` (N, 3),
``betas`` (>= 10,), ``gender`` (str), ``mocap_framerate`` (scalar); Z-up world. Processed clips
keep that layout with ``poses`` (N, 72) (body joints; the two hand joints zero), ``betas`` (10,),
``mocap_framerate`` = 30 and the floor at z = 0.

Preprocessing (the one HuMoR describes and SmartMocap follows), :func:`preprocess_clip`:

1. resample to 30 fps: rotations by quaternion slerp, translation linearly (duration kept);
2. drop the first and last 10 % of the frames, then drop clips shorter than 1 s;
3. floor: the lower toe joint's height in "resting" frames (its speed below ``rest_speed``); the
   floor is a low percentile of them, minus the toe joint's rest height above the mesh sole, so that the
   resting mesh touches z = 0;
4. raised terrain: a clip whose resting lower toe is more than ``terrain_height`` above that floor
   in more than ``terrain_fraction`` of the resting frames (stairs, platforms) is rejected;
5. name filters: clips whose path (relative to the AMASS root, lower case) contains any of
   ``exclude`` are skipped (default: HuMoR's treadmill and skating subsets).
"""

from __future__ import annotations

import fnmatch
import math
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from smartmocap.body.skeleton import JOINT_INDEX, NUM_BODY_JOINTS
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot

TARGET_FPS = 30.0
TOE_JOINTS = (JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"])

# HuMoR's excluded subsets as glob patterns on the lower-case path relative to the AMASS root:
# treadmill takes (any "treadmill" file, and BioMotionLab_NTroje / BMLrub "normal_*" takes, which
# are its treadmill walking and jogging) and ice-skating takes.
DEFAULT_EXCLUDE: tuple[str, ...] = (
    "*treadmill*", "*biomotionlab_ntroje/*normal_*", "*bmlrub/*normal_*", "*skating*",
)


# ---------------------------------------------------------------------------------------------
# Resampling
# ---------------------------------------------------------------------------------------------
def resample_times(num_frames: int, src_fps: float, dst_fps: float) -> np.ndarray:
    """Source-frame positions (fractional) of the resampled frames, duration kept.

    ``-> (M,)`` with ``M = floor((num_frames - 1) * dst_fps / src_fps + 1e-6) + 1``.
    """
    m = int(math.floor((num_frames - 1) * dst_fps / src_fps + 1e-6)) + 1
    return np.arange(m, dtype=np.float64) * (src_fps / dst_fps)


def resample_linear(x: Tensor, src_fps: float, dst_fps: float) -> Tensor:
    """Linear resampling along dim 0. ``(N, ...) -> (M, ...)``."""
    if abs(src_fps - dst_fps) < 1e-9:
        return x
    s = torch.as_tensor(resample_times(x.shape[0], src_fps, dst_fps), dtype=x.dtype)
    i0 = s.floor().long().clamp(max=x.shape[0] - 1)
    i1 = (i0 + 1).clamp(max=x.shape[0] - 1)
    a = (s - i0.to(s.dtype)).reshape((-1,) + (1,) * (x.dim() - 1))
    return x[i0] * (1 - a) + x[i1] * a


def slerp(q0: Tensor, q1: Tensor, a: Tensor) -> Tensor:
    """Quaternion slerp along the short arc. ``(..., 4), (..., 4), (..., 1) -> (..., 4)``."""
    d = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(d < 0, -q1, q1)
    d = d.abs().clamp(max=1.0)
    theta = torch.acos(d)
    s = torch.sin(theta)
    small = s < 1e-6
    s_safe = torch.where(small, torch.ones_like(s), s)
    w0 = torch.where(small, 1 - a, torch.sin((1 - a) * theta) / s_safe)
    w1 = torch.where(small, a, torch.sin(a * theta) / s_safe)
    q = w0 * q0 + w1 * q1
    return q / q.norm(dim=-1, keepdim=True)


def resample_rotations(R: Tensor, src_fps: float, dst_fps: float) -> Tensor:
    """Slerp resampling of rotation matrices along dim 0. ``(N, ..., 3, 3) -> (M, ..., 3, 3)``."""
    if abs(src_fps - dst_fps) < 1e-9:
        return R
    q = rot.matrix_to_quaternion(R)
    s = torch.as_tensor(resample_times(R.shape[0], src_fps, dst_fps), dtype=R.dtype)
    i0 = s.floor().long().clamp(max=R.shape[0] - 1)
    i1 = (i0 + 1).clamp(max=R.shape[0] - 1)
    a = (s - i0.to(s.dtype)).reshape((-1,) + (1,) * (q.dim() - 1))
    return rot.quaternion_to_matrix(slerp(q[i0], q[i1], a.expand(q[i0].shape[:-1] + (1,))))


# ---------------------------------------------------------------------------------------------
# Floor
# ---------------------------------------------------------------------------------------------
@dataclass
class FloorConfig:
    """Floor detection and raised-terrain rejection."""

    rest_speed: float = 0.2
    """A toe is resting when its speed is below this (m/s)."""
    percentile: float = 5.0
    """The floor is this percentile of the resting toe heights (robust minimum)."""
    terrain_height: float = 0.1
    """Resting toes more than this (m) above the floor count as standing on raised terrain."""
    terrain_fraction: float = 0.1
    """Reject the clip when more than this fraction of resting frames are raised."""


def sole_offset(body_model: Any, betas: Tensor | None = None) -> float:
    """Height (m) of the toe joints above the lowest mesh vertex in the rest pose (mean of L/R)."""
    dtype = body_model.v_template.dtype
    b = torch.zeros(body_model.num_betas, dtype=dtype) if betas is None else betas.to(dtype)
    eye = torch.eye(3, dtype=dtype)
    out = body_model(b, eye, eye.expand(NUM_BODY_JOINTS - 1, 3, 3), torch.zeros(3, dtype=dtype),
                     return_vertices=True)
    up = out.vertices[..., 1]  # the body frame is Y-up
    return float((out.joints[..., list(TOE_JOINTS), 1].mean() - up.min()).item())


def estimate_floor(toes_w: np.ndarray, fps: float, sole: float, cfg: FloorConfig = FloorConfig()
                   ) -> tuple[float, float]:
    """Floor height and raised-terrain fraction from toe trajectories.

    ``toes_w (N, 2, 3)`` world toe joints (Z up) -> ``(floor_z, raised_fraction)``. Per frame the
    lower toe counts; it is resting when its speed is below ``cfg.rest_speed``. ``floor_z`` is
    where the mesh sole of a resting foot is (subtract it from z to put the floor at 0) and
    ``raised_fraction`` the fraction of resting frames whose lower toe is more than
    ``cfg.terrain_height`` above the floor.
    """
    # per frame the lower toe (at least one foot is down whenever the body is supported)
    low = np.argmin(toes_w[..., 2], axis=-1)  # (N,)
    if toes_w.shape[0] >= 2:
        v = np.linalg.norm(np.diff(toes_w, axis=0), axis=-1) * fps  # (N-1, 2)
        v = np.concatenate([v[:1], v], 0)
        rest = np.take_along_axis(v, low[:, None], -1)[:, 0] < cfg.rest_speed
    else:
        rest = np.ones(toes_w.shape[0], dtype=bool)
    z = np.take_along_axis(toes_w[..., 2], low[:, None], -1)[:, 0]
    zr = z[rest] if rest.any() else z
    toe_floor = float(np.percentile(zr, cfg.percentile))
    raised = float(np.mean(zr > toe_floor + cfg.terrain_height))
    return toe_floor - sole, raised


# ---------------------------------------------------------------------------------------------
# Reading and preprocessing
# ---------------------------------------------------------------------------------------------
@dataclass
class AmassClip:
    """One motion in AMASS layout (Z-up world), body joints only."""

    poses: np.ndarray
    """(N, 72) axis-angle: root, 21 body joints, 2 hand joints (zero)."""
    trans: np.ndarray
    """(N, 3) SMPL translation, metres."""
    betas: np.ndarray
    """(10,) shape."""
    gender: str
    """neutral | male | female."""
    fps: float
    """Frame rate."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Further keys written to the .npz (e.g. ``retarget_residual_cm``, ``body_model``)."""


def read_amass(path: str | Path) -> AmassClip:
    """Read an AMASS-layout ``.npz``. Raises :class:`InputError` on a corrupt or wrong-layout file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - any failure to read is a bad file
        raise InputError(path, f"cannot read as .npz ({type(e).__name__}: {e})") from None
    for key in ("poses", "trans"):
        if key not in data:
            raise InputError(path, f"not an AMASS clip: missing {key!r} (keys: {', '.join(sorted(data))})")
    fps_key = "mocap_framerate" if "mocap_framerate" in data else "mocap_frame_rate" if "mocap_frame_rate" in data else None
    if fps_key is None:
        raise InputError(path, "not an AMASS clip: missing 'mocap_framerate'")
    poses = np.asarray(data["poses"], dtype=np.float64)
    trans = np.asarray(data["trans"], dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] not in (72, 156, 165, 66):
        raise InputError(path, f"'poses' has shape {poses.shape}; expected (N, 156) SMPL+H or (N, 72) SMPL")
    if trans.shape != (poses.shape[0], 3):
        raise InputError(path, f"'trans' has shape {trans.shape}; expected ({poses.shape[0]}, 3)")
    if poses.shape[0] == 0:
        raise InputError(path, "clip has no frames")
    try:
        fps = float(np.asarray(data[fps_key]).reshape(()))
    except (TypeError, ValueError):
        raise InputError(path, f"{fps_key!r} must be one number") from None
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(path, f"frame rate must be positive (got {fps})")
    if not (np.all(np.isfinite(poses)) and np.all(np.isfinite(trans))):
        raise InputError(path, "NaN or infinite values in 'poses' or 'trans'")
    betas = np.zeros(10)
    if "betas" in data:
        b = np.asarray(data["betas"], dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(b)):
            raise InputError(path, "NaN in 'betas'")
        betas[: min(10, b.size)] = b[:10]
    gender = "neutral"
    if "gender" in data:
        g = np.asarray(data["gender"])
        g = g.item() if g.shape == () else g.reshape(-1)[0]
        gender = (g.decode() if isinstance(g, bytes) else str(g)).strip().lower() or "neutral"
    poses72 = np.zeros((poses.shape[0], 72))
    poses72[:, :66] = poses[:, :66]
    extra = {k: v for k, v in data.items() if k in ("retarget_residual_cm", "body_model")}
    return AmassClip(poses72, trans, betas, gender, fps, extra)


def write_clip(path: str | Path, clip: AmassClip) -> None:
    """Write ``clip`` as an AMASS-layout ``.npz`` (float32 arrays)."""
    np.savez(path, poses=clip.poses.astype(np.float32), trans=clip.trans.astype(np.float32),
             betas=clip.betas.astype(np.float32), gender=np.array(clip.gender),
             mocap_framerate=np.array(clip.fps, dtype=np.float64), **clip.extra)


def clip_tensors(clip: AmassClip, dtype: torch.dtype = torch.float32) -> tuple[Tensor, Tensor, Tensor]:
    """``(global_orient (N,3,3), body_pose (N,21,3,3), transl (N,3))`` of a clip."""
    aa = torch.as_tensor(clip.poses[:, :66].reshape(-1, 22, 3), dtype=dtype)
    R = rot.axis_angle_to_matrix(aa)
    return R[:, 0], R[:, 1:], torch.as_tensor(clip.trans, dtype=dtype)


def clip_joints(clip: AmassClip, body_model: Any) -> Tensor:
    """World joints ``(N, 24, 3)`` of a clip with its own shape."""
    go, bp, tr = clip_tensors(clip, body_model.v_template.dtype)
    betas = torch.as_tensor(clip.betas, dtype=go.dtype)
    with torch.no_grad():
        return body_model(betas, go, bp, tr, return_vertices=False).joints


def resample_clip(clip: AmassClip, fps: float = TARGET_FPS) -> AmassClip:
    """Slerp the joint rotations, interpolate the translation linearly; duration kept."""
    if abs(clip.fps - fps) < 1e-9:
        return clip
    aa = torch.as_tensor(clip.poses.reshape(-1, 24, 3))
    R = resample_rotations(rot.axis_angle_to_matrix(aa), clip.fps, fps)
    poses = rot.matrix_to_axis_angle(R).reshape(-1, 72).numpy()
    trans = resample_linear(torch.as_tensor(clip.trans), clip.fps, fps).numpy()
    extra = dict(clip.extra)
    if "retarget_residual_cm" in extra:
        extra["retarget_residual_cm"] = resample_linear(
            torch.as_tensor(np.asarray(extra["retarget_residual_cm"], dtype=np.float64)), clip.fps, fps).numpy()
    return AmassClip(poses, trans, clip.betas, clip.gender, fps, extra)


@dataclass
class AmassConfig:
    """AMASS preprocessing (HuMoR-style)."""

    fps: float = TARGET_FPS
    """Output frame rate."""
    trim_fraction: float = 0.1
    """Fraction of frames dropped at each end."""
    min_seconds: float = 1.0
    """Clips shorter than this after trimming are dropped."""
    exclude: list[str] = field(default_factory=lambda: list(DEFAULT_EXCLUDE))
    """Glob patterns (``fnmatch``, case-insensitive) on the clip path relative to the root, with
    ``/`` separators; a clip matching any is skipped. A pattern without ``*`` matches as a substring."""
    floor: FloorConfig = field(default_factory=FloorConfig)
    """Floor detection and raised-terrain rejection."""
    body_model: str = "standin"
    """Body model for the joints the floor needs ("standin" or a model path)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class ClipRejected(Exception):
    """A valid clip that preprocessing drops (too short, raised terrain); the message says why."""


def excluded(rel_path: str, patterns: list[str]) -> str | None:
    """The first pattern that ``rel_path`` matches (see :attr:`AmassConfig.exclude`), else None."""
    low = rel_path.replace("\\", "/").lower()
    for p in patterns:
        pl = p.lower()
        if ("*" in pl or "?" in pl) and fnmatch.fnmatchcase(low, pl) or pl in low:
            return p
    return None


def put_floor_at_zero(clip: AmassClip, body_model: Any, cfg: FloorConfig) -> tuple[AmassClip, float]:
    """Shift ``trans`` so the floor is z = 0. Returns the clip and its raised-terrain fraction."""
    joints = clip_joints(clip, body_model).double().numpy()
    sole = sole_offset(body_model, torch.as_tensor(clip.betas))
    floor_z, raised = estimate_floor(joints[:, list(TOE_JOINTS)], clip.fps, sole, cfg)
    trans = clip.trans.copy()
    trans[:, 2] -= floor_z
    return AmassClip(clip.poses, trans, clip.betas, clip.gender, clip.fps, clip.extra), raised


def preprocess_clip(clip: AmassClip, body_model: Any, cfg: AmassConfig = AmassConfig(),
                    path: str | Path | None = None) -> AmassClip:
    """Resample, trim, floor; raises :class:`ClipRejected` for short or raised-terrain clips."""
    c = resample_clip(clip, cfg.fps)
    n = c.poses.shape[0]
    k = int(math.floor(n * cfg.trim_fraction))
    keep = slice(k, n - k)
    extra = {key: (np.asarray(v)[keep] if key == "retarget_residual_cm" else v) for key, v in c.extra.items()}
    c = AmassClip(c.poses[keep], c.trans[keep], c.betas, c.gender, c.fps, extra)
    n_keep = c.poses.shape[0]
    if n_keep < cfg.min_seconds * cfg.fps:
        raise ClipRejected(f"{n_keep} frames after trimming, under {cfg.min_seconds:g} s")
    c, raised = put_floor_at_zero(c, body_model, cfg.floor)
    if raised > cfg.floor.terrain_fraction:
        raise ClipRejected(f"raised terrain: {100 * raised:.0f}% of resting frames have the lower toe more than "
                           f"{cfg.floor.terrain_height:g} m above the floor")
    return c


def find_clips(root: str | Path) -> list[Path]:
    """All ``.npz`` files under ``root`` (sorted), skipping AMASS's per-subject ``shape.npz``."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise InputError(root, "AMASS root does not exist")
    return sorted(p for p in root.rglob("*.npz") if p.name not in ("shape.npz",))


def warn_skip(path: Path, why: str) -> None:
    warnings.warn(f"skipping {path}: {why}", stacklevel=2)
