"""Training views for the regressor, generated on the fly: mocap windows seen by random cameras.

:class:`ParamWindowDataset` yields random windows of SMPL parameters from the processed clips
(training split). :func:`render_views` turns a batch of them into what a detector would give
one camera, and the truth the regressor learns:

1. **Body**: a random shape (``betas ~ N(0, betas_std)`` in the body model's shape space) posed
   by the window; the 28 union keypoints (``layout.py``) from the same regressors as
   ``smartmocap synth`` (:class:`smartmocap.body.keypoints.KeypointRegressor`).
2. **Placement**: every keypoint of a sequence is moved by a random offset (``placement_cm``
   per axis) in the frame of its anchor joint, and the hips additionally ``hip_raise_cm`` up and
   ``hip_widen_cm`` outwards (real detectors put hips higher and wider than SMPL's joints); the
   truth stays the body model's own.
3. **Camera**: at a horizontal distance ``distance_m`` (log-uniform) and ``height_m`` above the
   ground at any azimuth, aimed at the body with an angular offset of up to ``off_centre`` of
   the half field of view (``edge_prob`` of the views further, so the body is cut by the image
   border), rolled by up to ``roll_deg``; focal ``focal_x_width`` x the image width, narrowed so
   the body spans ``body_px_fraction`` of the image height; ``moving_prob`` of the cameras move
   (a drifting, shaking operator or drone that follows the subject).
4. **Detections**: visibility and the detector noise model of ``smartmocap synth``
   (:mod:`smartmocap.synth.noise`: face points hidden on the back of the head, confidence-scaled
   pixel noise, drops, outliers, points outside the image removed) at a per-sequence noise level,
   and one of the five keypoint formats' points (the others masked).

All randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from smartmocap.body.keypoints import KeypointRegressor
from smartmocap.data.amass import read_amass
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot
from smartmocap.geometry.cameras import look_at, project
from smartmocap.regressor.layout import ANCHOR_JOINT, FORMAT_MASKS, NUM_POINTS, UNION_FORMAT, UNION_NAMES
from smartmocap.regressor.normalize import normalize_keypoints
from smartmocap.synth.noise import NoiseConfig, detector_noise, face_hidden, image_mask
from smartmocap.synth.rigs import low_pass, smooth_noise

_CHAINS = (("shoulder", "elbow", "wrist"), ("knee", "ankle"))
"""Limbs whose points share :attr:`ViewSamplerConfig.chain_offset_cm` (names without the side)."""

IMAGE_SIZES = ((1920, 1080), (1280, 720), (1080, 1920), (720, 1280), (1440, 1080), (1000, 1000))
"""(width, height) choices of the virtual cameras: landscape and portrait video, 4:3, square."""


@dataclass
class ViewSamplerConfig:
    """Ranges of the random cameras and detections of :func:`render_views`."""

    distance_m: list[float] = field(default_factory=lambda: [1.5, 20.0])
    """Horizontal camera-to-body distance range (log-uniform), metres."""
    height_m: list[float] = field(default_factory=lambda: [0.3, 10.0])
    """Camera height above the ground; half the cameras in the lowest quarter (handheld,
    tripods), the rest uniform over the range (drones, balconies)."""
    roll_deg: float = 10.0
    """Largest roll about the optical axis."""
    focal_x_width: list[float] = field(default_factory=lambda: [0.5, 2.0])
    """Focal length range as a multiple of the image width."""
    body_px_fraction: list[float] = field(default_factory=lambda: [0.1, 1.1])
    """Range of the body's height in the image as a fraction of the image height (the focal is
    narrowed into this)."""
    off_centre: float = 0.6
    """Largest aiming offset as a fraction of the half field of view."""
    edge_prob: float = 0.15
    """Fraction of views aimed off by 0.6-1.1 of the half field of view (body cut by the border)."""
    moving_prob: float = 0.5
    """Fraction of moving cameras."""
    moving_speed_mps: float = 1.5
    """Largest drift speed of a moving camera."""
    shake_deg: float = 1.5
    """RMS orientation shake of a moving camera."""
    noise_px: list[float] = field(default_factory=lambda: [0.5, 8.0])
    """Per-sequence pixel noise of a confidence-1 keypoint (log-uniform; ``smartmocap synth``'s
    default is 2)."""
    real_noise: float = 0.0
    """Fraction of sequences whose pixel noise is synth's ``real`` model (the noise measured on
    real detections: ~2.2 % of the body's image height, gross errors on the limbs) instead of the
    gaussian ``noise_px``; 0 draws no extra random number (the stream of the earlier weights)."""
    drop: list[float] = field(default_factory=lambda: [0.0, 0.3])
    """Per-sequence range of the probability that a visible keypoint is dropped."""
    outliers: list[float] = field(default_factory=lambda: [0.0, 0.03])
    """Per-sequence range of the outlier probability."""
    placement_cm: float = 2.5
    """Standard deviation per axis of each keypoint's per-sequence placement offset."""
    hip_raise_cm: list[float] = field(default_factory=lambda: [0.0, 6.0])
    """Per-sequence range of how far above the body model's hip joints the detector's hips sit."""
    hip_widen_cm: list[float] = field(default_factory=lambda: [0.0, 4.0])
    """Per-sequence range of how far outside the hip joints the detector's hips sit."""
    chain_offset_cm: float = 0.0
    """Standard deviation per axis of a per-sequence offset shared by the points of each limb (arm:
    shoulder, elbow, wrist; leg: knee, ankle), mirrored between the sides, in each point's anchor
    frame: other skeletons and detectors move a whole limb's points the same way (a mocap
    skeleton's shoulders 5 cm lower and narrower than the body model's). 0 draws no random number
    (the stream of the earlier weights)."""
    neck_shift_cm: list[float] = field(default_factory=lambda: [0.0, 0.0])
    """Per-sequence range of the neck point's shift along the chest's up axis (OpenPose puts it
    between the shoulders, a mocap skeleton at the base of the neck); [0, 0] draws no random number."""
    betas_std: float = 1.0
    """Standard deviation of the random shapes (clipped to +-2.5)."""

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        for name in ("distance_m", "height_m", "focal_x_width", "body_px_fraction", "noise_px", "drop", "outliers",
                     "hip_raise_cm", "hip_widen_cm", "neck_shift_cm"):
            v = getattr(self, name)
            if len(v) != 2 or not v[0] <= v[1]:
                raise ValueError(f"views.{name} must be [lo, hi] with lo <= hi, got {v}")
        if self.distance_m[0] <= 0 or self.focal_x_width[0] <= 0 or self.noise_px[0] <= 0:
            raise ValueError("views.distance_m, focal_x_width and noise_px must be positive")
        for name in ("off_centre", "edge_prob", "moving_prob", "real_noise"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"views.{name} must be in [0, 1], got {getattr(self, name)}")
        if not (0.0 <= self.drop[1] < 1.0 and 0.0 <= self.outliers[1] < 1.0):
            raise ValueError("views.drop and views.outliers must be probabilities below 1")
        if self.chain_offset_cm < 0 or self.placement_cm < 0:
            raise ValueError("views.chain_offset_cm and views.placement_cm must be >= 0")


# ---- windows of motion -----------------------------------------------------------------------

class ParamWindowDataset(Dataset):
    """Random windows of SMPL parameters from processed clips (re-drawn by :meth:`set_epoch`).

    Items: ``{"global_orient": (T, 3), "body_pose": (T, 21, 3), "transl": (T, 3)}`` float32
    axis-angle / metres in the clip's Z-up world, ``"clip": int`` (index into :attr:`paths`).
    Clips shorter than ``window`` are skipped; a clip listed twice (oversampling) is read once.
    """

    def __init__(self, clip_paths: Sequence[str | Path], window: int = 64, windows_per_clip: int = 1,
                 generator: torch.Generator | None = None):
        if window < 1 or windows_per_clip < 1:
            raise ValueError("window and windows_per_clip must be >= 1")
        self.window, self.windows_per_clip = int(window), int(windows_per_clip)
        self.paths: list[Path] = []
        self._clips: list[tuple[Tensor, Tensor, Tensor]] = []
        loaded: dict[Path, int] = {}
        for p in clip_paths:
            p = Path(p)
            if p in loaded:
                self.paths.append(p)
                self._clips.append(self._clips[loaded[p]])
                continue
            clip = read_amass(p)
            n = clip.poses.shape[0]
            if n < self.window:
                continue
            loaded[p] = len(self.paths)
            self.paths.append(p)
            self._clips.append((torch.as_tensor(clip.poses[:, :3], dtype=torch.float32),
                                torch.as_tensor(clip.poses[:, 3:66].reshape(n, 21, 3), dtype=torch.float32),
                                torch.as_tensor(clip.trans, dtype=torch.float32)))
        if not self.paths:
            raise InputError(Path(clip_paths[0]).parent if clip_paths else None,
                             f"no clip of at least {self.window} frames")
        gen = generator if generator is not None else torch.Generator().manual_seed(0)
        self._seed = int(torch.randint(0, 2 ** 62, (1,), generator=gen).item())
        self.set_epoch(0)

    def set_epoch(self, epoch: int) -> None:
        """Draw the window starts of ``epoch`` (deterministic given the generator's seed)."""
        g = torch.Generator().manual_seed(self._seed + int(epoch))
        starts = []
        for go, _, _ in self._clips:
            hi = go.shape[0] - self.window + 1
            starts.append(torch.randint(0, hi, (self.windows_per_clip,), generator=g))
        self._starts = torch.stack(starts).flatten()  # (num_clips * windows_per_clip,)

    def __len__(self) -> int:
        return len(self._clips) * self.windows_per_clip

    def __getitem__(self, i: int) -> dict[str, Any]:
        c = i // self.windows_per_clip
        s = int(self._starts[i])
        go, bp, tr = self._clips[c]
        sl = slice(s, s + self.window)
        return {"global_orient": go[sl], "body_pose": bp[sl], "transl": tr[sl], "clip": c}


# ---- cameras ---------------------------------------------------------------------------------

def _uniform(rng: np.random.Generator, lohi: Sequence[float], size=None) -> np.ndarray:
    return rng.uniform(float(lohi[0]), float(lohi[1]), size=size)


def _log_uniform(rng: np.random.Generator, lohi: Sequence[float], size=None) -> np.ndarray:
    return np.exp(rng.uniform(math.log(lohi[0]), math.log(lohi[1]), size=size))


def sample_cameras(pelvis_w: np.ndarray, cfg: ViewSamplerConfig, rng: np.random.Generator, fps: float = 30.0
                   ) -> dict[str, np.ndarray]:
    """Random cameras around each sequence (module docstring, step 3).

    ``pelvis_w (B, T, 3)`` -> ``R_w2c (B, T, 3, 3)``, ``t_w2c (B, T, 3)``, ``K (B, 3, 3)``,
    ``image_size (B, 2)`` int, ``moving (B,)`` bool (float64 numpy).
    """
    B, T = pelvis_w.shape[:2]
    sizes = np.array([IMAGE_SIZES[i] for i in rng.integers(0, len(IMAGE_SIZES), size=B)], dtype=np.int64)
    W, H = sizes[:, 0].astype(np.float64), sizes[:, 1].astype(np.float64)
    dist = _log_uniform(rng, cfg.distance_m, B)
    lo_h, hi_h = cfg.height_m
    low = rng.random(B) < 0.5
    height = np.where(low, rng.uniform(lo_h, lo_h + 0.25 * (hi_h - lo_h), B), rng.uniform(lo_h, hi_h, B))
    aim_z = rng.uniform(0.6, 1.2, B)
    rng3 = np.sqrt(dist ** 2 + (height - aim_z) ** 2)  # distance to the aim point
    f = _uniform(rng, cfg.focal_x_width, B) * W
    f_lo = cfg.body_px_fraction[0] * H * rng3 / 1.75
    f_hi = cfg.body_px_fraction[1] * H * rng3 / 1.75
    f = np.clip(f, f_lo, np.maximum(f_hi, f_lo))
    K = np.zeros((B, 3, 3))
    K[:, 0, 0] = K[:, 1, 1] = f
    K[:, 0, 2] = (W - 1) / 2 + rng.uniform(-0.02, 0.02, B) * W
    K[:, 1, 2] = (H - 1) / 2 + rng.uniform(-0.02, 0.02, B) * H
    K[:, 2, 2] = 1.0

    centre = pelvis_w.mean(1)  # (B, 3)
    az = rng.uniform(0, 2 * math.pi, B)
    cam0 = np.stack([centre[:, 0] + dist * np.cos(az), centre[:, 1] + dist * np.sin(az), height], -1)  # (B, 3)
    moving = rng.random(B) < cfg.moving_prob
    t = (np.arange(T) - (T - 1) / 2) / fps
    centers = np.repeat(cam0[:, None], T, 1)  # (B, T, 3)
    targets = np.repeat(np.concatenate([centre[:, :2], aim_z[:, None]], -1)[:, None], T, 1)
    shake = np.zeros((B, T, 3))
    for b in np.flatnonzero(moving):
        v = rng.normal(size=3) * np.array([1.0, 1.0, 0.2])
        v *= rng.uniform(0, cfg.moving_speed_mps) / max(np.linalg.norm(v), 1e-9)
        centers[b] += v[None] * t[:, None] + smooth_noise(rng, T, fps, 3, 0.05, (0.2, 1.5))
        follow = low_pass(pelvis_w[b], fps, 0.8)
        targets[b, :, :2] = follow[:, :2]
        shake[b] = smooth_noise(rng, T, fps, 3, math.radians(cfg.shake_deg), (0.3, 2.0))
    centers[..., 2] = np.maximum(centers[..., 2], 0.1)
    R, _ = look_at(torch.from_numpy(centers), torch.from_numpy(targets))
    # aiming offset (yaw, pitch in the camera frame), roll about the optical axis, shake
    half_h = np.arctan(0.5 * W / f)
    half_v = np.arctan(0.5 * H / f)
    frac = rng.uniform(-cfg.off_centre, cfg.off_centre, (B, 2))
    edge = rng.random(B) < cfg.edge_prob
    frac[edge] = rng.choice([-1.0, 1.0], (int(edge.sum()), 2)) * rng.uniform(0.6, 1.1, (int(edge.sum()), 2))
    yaw, pitch = frac[:, 0] * half_h, frac[:, 1] * half_v
    roll = np.radians(rng.uniform(-cfg.roll_deg, cfg.roll_deg, B))
    aa = np.stack([pitch, yaw, roll], -1)[:, None] + shake  # (B, T, 3) small camera-frame rotations
    R = rot.axis_angle_to_matrix(torch.from_numpy(aa)) @ R  # rotate about the camera centre
    R = R.numpy()
    tvec = -np.einsum("btij,btj->bti", R, centers)
    return {"R_w2c": R, "t_w2c": tvec, "K": K, "image_size": sizes, "moving": moving}


# ---- views -----------------------------------------------------------------------------------

def union_regressor(body_model):
    """The body -> 28 union keypoints regressor of ``body_model``."""
    return KeypointRegressor(body_model, UNION_FORMAT)


def body_keypoints(body_model, regressor, betas: Tensor, global_orient: Tensor, body_pose: Tensor, transl: Tensor
                   ) -> tuple[Tensor, Tensor]:
    """``joints (..., 22, 3)`` and union ``keypoints (..., 28, 3)`` of posed bodies (rotation matrices)."""
    joints, points = body_model.joints_and_points(betas, global_orient, body_pose, transl, regressor.vertex_ids)
    return joints, regressor(joints, points)


def detect_points(kp_w: Tensor, cams: dict[str, np.ndarray], cfg: ViewSamplerConfig, rng: np.random.Generator,
                  fmt_mask: np.ndarray | None = None) -> dict[str, Tensor]:
    """What a detector writes of world points seen by :func:`sample_cameras`'s cameras (module
    docstring, step 4).

    ``kp_w (B, T, 28, 3)`` float64 union points in the world; ``fmt_mask (28,) | None``: the points
    the detector has (None: one of the five formats drawn per sequence). Returns float32 network
    input ``points (B, T, 28, 3)``, ``box (B, T, 3)``, ``frame_ok (B, T)`` bool, the detections
    ``kp2d_obs (B, T, 28, 3)`` pixels + confidence, and ``visible (B, T, 28)`` bool.
    """
    B, T = kp_w.shape[:2]
    R = torch.from_numpy(cams["R_w2c"])
    t = torch.from_numpy(cams["t_w2c"])
    K = torch.from_numpy(cams["K"])
    uv, depth = project(kp_w, R, t, K[:, None])  # (B, T, 28, 2), (B, T, 28)
    uv_np, depth_np = uv.numpy(), depth.numpy()
    in_view = image_mask(uv_np, depth_np, cams["image_size"])
    centers = -np.einsum("btji,btj->bti", cams["R_w2c"], cams["t_w2c"])  # (B, T, 3)
    hidden = face_hidden(kp_w.reshape(B * T, NUM_POINTS, 3).numpy(), UNION_NAMES, centers.reshape(1, B * T, 3))
    in_view &= ~hidden.reshape(B, T, NUM_POINTS)
    if fmt_mask is None:
        fmt = rng.integers(0, len(FORMAT_MASKS), size=B)
        in_view &= FORMAT_MASKS[fmt][:, None, :]
    else:
        in_view &= np.asarray(fmt_mask, dtype=bool)[None, None, :]
    obs = np.zeros((B, T, NUM_POINTS, 3), dtype=np.float32)
    for b in range(B):
        noise = NoiseConfig(noise_px=float(_log_uniform(rng, cfg.noise_px)), drop=float(_uniform(rng, cfg.drop)),
                            outliers=float(_uniform(rng, cfg.outliers)))
        if cfg.real_noise > 0 and rng.random() < cfg.real_noise:
            noise = NoiseConfig(drop=noise.drop, outliers=noise.outliers, model="real")
        obs[b] = detector_noise(uv_np[b:b + 1], in_view[b:b + 1], noise, rng, names=UNION_NAMES).kp2d_obs[0]
    kp2d_obs = torch.from_numpy(obs)
    points, box, frame_ok = normalize_keypoints(kp2d_obs.double(), K)
    f32 = torch.float32
    return {"points": points.to(f32), "box": box.to(f32), "frame_ok": frame_ok, "kp2d_obs": kp2d_obs,
            "visible": torch.from_numpy(in_view)}


def render_views(params: dict[str, Tensor], body_model, regressor, cfg: ViewSamplerConfig, rng: np.random.Generator,
                 fps: float = 30.0) -> dict[str, Tensor]:
    """One random view of each window in ``params`` (module docstring).

    ``params``: ``global_orient (B, T, 3)``, ``body_pose (B, T, 21, 3)`` axis-angle, ``transl (B, T, 3)``.
    Returns float32 tensors: network input ``points (B, T, 28, 3)``, ``box (B, T, 3)``,
    ``frame_ok (B, T)``; what a detector wrote, ``kp2d_obs (B, T, 28, 3)`` pixels; cameras ``K (B, 3, 3)``,
    ``R_w2c (B, T, 3, 3)``; truth in the camera frame: ``global_orient_c (B, T, 3, 3)``,
    ``body_pose (B, T, 21, 3, 3)``, ``transl_c (B, T, 3)`` (pelvis), ``up_c (B, T, 3)``,
    ``betas (B, 10)``, ``joints_c (B, T, 22, 3)``, ``kp3d_c (B, T, 28, 3)`` (the body model's own
    points, no placement offsets), ``visible (B, T, 28)`` bool.
    """
    go = params["global_orient"].double()
    B, T = go.shape[:2]
    R_go = rot.axis_angle_to_matrix(go)  # (B, T, 3, 3)
    R_bp = rot.axis_angle_to_matrix(params["body_pose"].double())  # (B, T, 21, 3, 3)
    tr = params["transl"].double()
    nb = body_model.num_betas
    betas = torch.from_numpy(np.clip(rng.normal(0.0, cfg.betas_std, (B, nb)), -2.5, 2.5))
    with torch.no_grad():
        out = body_model(betas[:, None], R_go, R_bp, tr, return_vertices=False)
        joints_w, kp3d_w = body_keypoints(body_model, regressor, betas[:, None], R_go, R_bp, tr)
    joints_w, kp3d_w = joints_w.double(), kp3d_w.double()
    R_glob = out.R_global[:, :, :22].double()  # (B, T, 22, 3, 3)

    # per-sequence placement of the detector's points, in each point's anchor frame
    off = rng.normal(0.0, cfg.placement_cm / 100.0, (B, NUM_POINTS, 3))
    raise_m = _uniform(rng, cfg.hip_raise_cm, B) / 100.0
    widen_m = _uniform(rng, cfg.hip_widen_cm, B) / 100.0
    for name, side in (("left_hip", 1.0), ("right_hip", -1.0)):  # body frame: +X left, +Y up
        k = UNION_NAMES.index(name)
        off[:, k, 0] += side * widen_m
        off[:, k, 1] += raise_m
    if cfg.chain_offset_cm > 0:
        for chain in _CHAINS:
            shift = rng.normal(0.0, cfg.chain_offset_cm / 100.0, (B, 3))
            for name in chain:
                for side, sign in (("left_", 1.0), ("right_", -1.0)):
                    off[:, UNION_NAMES.index(side + name)] += shift * np.array([sign, 1.0, 1.0])
    if any(cfg.neck_shift_cm):
        off[:, UNION_NAMES.index("neck"), 1] += _uniform(rng, cfg.neck_shift_cm, B) / 100.0
    R_anchor = R_glob[:, :, torch.as_tensor(ANCHOR_JOINT)]  # (B, T, 28, 3, 3)
    kp_det_w = kp3d_w + torch.einsum("btkij,bkj->btki", R_anchor, torch.from_numpy(off))

    cams = sample_cameras(joints_w[:, :, 0].numpy(), cfg, rng, fps)
    R = torch.from_numpy(cams["R_w2c"])
    t = torch.from_numpy(cams["t_w2c"])
    K = torch.from_numpy(cams["K"])
    det = detect_points(kp_det_w, cams, cfg, rng)

    # truth in the camera frame
    joints_c = torch.einsum("btij,btkj->btki", R, joints_w) + t[:, :, None]
    kp3d_c = torch.einsum("btij,btkj->btki", R, kp3d_w) + t[:, :, None]
    f32 = torch.float32
    return {
        "points": det["points"], "box": det["box"], "frame_ok": det["frame_ok"], "kp2d_obs": det["kp2d_obs"],
        "K": K.to(f32), "R_w2c": R.to(f32),
        "global_orient_c": (R @ R_go).to(f32), "body_pose": R_bp.to(f32), "transl_c": joints_c[:, :, 0].to(f32),
        "up_c": R[..., :, 2].to(f32), "betas": betas.to(f32), "joints_c": joints_c.to(f32),
        "kp3d_c": kp3d_c.to(f32), "visible": det["visible"],
    }
