"""A detector-like noise model for projected keypoints.

From noiseless projections ``kp2d_clean (C, T, K, 2)`` and where they can be seen
(``in_view (C, T, K)``: a body counterpart exists, in front of the camera, inside the image
(:func:`image_mask`), and not on the far side of the head (:func:`face_hidden`: a detector finds
no nose or eyes on the back of a head, nor the far ear of a head seen in profile)):

- every visible keypoint gets a confidence in ``[conf_min, 1]`` (Beta-distributed, mostly high
  like a real detector's) and Gaussian pixel noise of standard deviation
  ``sigma = noise_px / confidence`` per axis (uncertain keypoints are noisier);
- with probability ``drop`` a visible keypoint is dropped (missed detection);
- with probability ``outliers`` a visible, kept keypoint is an outlier: displaced by 50-200 px
  in a random direction from its true position, with a moderate confidence in [0.3, 0.7];
- invisible or dropped keypoints are written as ``(0, 0, 0)``;
- with ``swaps > 0``, runs of frames in which one camera's detector takes the person's left for
  the right (every ``left_*`` keypoint exchanged with its ``right_*`` counterpart, as real
  detectors do on a back view): each frame starts such a run in each camera with probability
  ``swaps``, of a length drawn from :data:`SWAP_FRAMES`.

``model="real"`` replaces the pixel noise by one measured on real detections (MediaPipe
BlazePose on Pose2Sim's four-phone capture, against the triangulation through the calibrated
cameras, ``benchmarks/real_pose2sim.py``): per-axis Gaussian noise proportional to the body's
height in the image (:data:`REAL_SIGMA_REL`, scaled by ``REAL_CONF_REF / confidence``), and per
body part a rate of gross errors (:data:`REAL_GROSS`: limb points mistaken for their neighbours or
the other side) displaced by an exponential distance of the given mean, in body heights, with
the detector's usual confidence (real gross errors are confident). Drops and 50-200 px outliers
apply on top as in the default model.

All randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from smartmocap.io.formats import side_permutation

OUTLIER_PX = (50.0, 200.0)
"""Range of an outlier's displacement from the true position, pixels."""
OUTLIER_CONF = (0.3, 0.7)
"""Range of an outlier's confidence."""
SWAP_FRAMES = (3, 15)
"""Range (inclusive) of the length of a left/right swap run, frames."""


REAL_SIGMA_REL = 0.0184
"""Per-axis noise std of the ``real`` model, in body heights (a 2D median error of 2.17 % of the
body's height, as measured)."""
REAL_CONF_REF = 0.85
"""Confidence at which the ``real`` model's noise is :data:`REAL_SIGMA_REL`."""
REAL_GROSS: dict[str, tuple[float, float]] = {
    "shoulder": (0.13, 0.13), "elbow": (0.30, 0.22), "wrist": (0.33, 0.27), "hand": (0.33, 0.27),
    "pinky": (0.33, 0.29), "index": (0.33, 0.29), "thumb": (0.33, 0.28), "knee": (0.16, 0.15),
    "ankle": (0.20, 0.20), "heel": (0.18, 0.20), "toe": (0.20, 0.21), "foot": (0.20, 0.22),
}
"""``real`` model: body-part name fragment -> (rate of gross errors, their mean distance in body
heights); measured share of errors above 4x the median and their mean. Face, neck and hip points
had none."""


def gross_error_rates(names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """``(rate (K,), mean distance (K,))`` of the ``real`` model for keypoint ``names``."""
    rate, dist = np.zeros(len(names)), np.zeros(len(names))
    for k, n in enumerate(names):
        for part, (r, d) in REAL_GROSS.items():
            if part in n:
                rate[k], dist[k] = r, d
                break
    return rate, dist


def body_height_px(kp2d: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Vertical extent ``(C, T)`` of the visible points of ``kp2d (C, T, K, 2)`` (0 where none)."""
    y = np.where(visible, kp2d[..., 1], np.nan)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: no visible point
        h = np.nanmax(y, -1) - np.nanmin(y, -1)
    return np.nan_to_num(h, nan=0.0)


@dataclass(frozen=True)
class NoiseConfig:
    """Parameters of :func:`detector_noise`."""

    noise_px: float = 2.0
    """Pixel noise standard deviation (per axis) of a keypoint with confidence 1."""
    drop: float = 0.02
    """Probability that a visible keypoint is missed (confidence 0)."""
    outliers: float = 0.01
    """Probability that a visible, kept keypoint is an outlier (displaced 50-200 px)."""
    conf_min: float = 0.3
    """Lowest confidence of a detected keypoint."""
    model: str = "gaussian"
    """``gaussian``: ``noise_px / confidence``; ``real``: the noise measured on real detections
    (module docstring; ``noise_px`` is then not used)."""
    swaps: float = 0.0
    """Probability per camera and frame that a left/right swap run starts (module docstring)."""

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        if not np.isfinite(self.noise_px) or self.noise_px < 0:
            raise ValueError(f"noise_px must be >= 0, got {self.noise_px}")
        for name in ("drop", "outliers", "swaps"):
            v = getattr(self, name)
            if not (0.0 <= v < 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1), got {v}")
        if not (0.0 < self.conf_min <= 1.0):
            raise ValueError(f"conf_min must be in (0, 1], got {self.conf_min}")
        if self.model not in ("gaussian", "real"):
            raise ValueError(f"model must be 'gaussian' or 'real', got {self.model!r}")


@dataclass
class Detections:
    """Noisy detections and the truth of how they were made (numpy)."""

    kp2d_obs: np.ndarray
    """(C, T, K, 3) float32 ``(x, y, confidence)``; ``(0, 0, 0)`` where not detected."""
    dropped: np.ndarray
    """(C, T, K) bool: visible but dropped."""
    outlier: np.ndarray
    """(C, T, K) bool: written as an outlier."""
    sigma_px: np.ndarray
    """(C, T, K) float32 per-axis noise standard deviation used (0 where not detected or outlier)."""
    swapped: np.ndarray | None = None
    """(C, T) bool: the camera's left and right keypoints exchanged in that frame (None: no swaps asked)."""


def image_mask(kp2d: np.ndarray, depth: np.ndarray, image_size: np.ndarray) -> np.ndarray:
    """Keypoints in front of the camera and inside the image.

    ``kp2d (C, T, K, 2)``, ``depth (C, T, K)``, ``image_size (C, 2)`` (width, height) ->
    ``(C, T, K)`` bool. NaN inputs are not visible. Pixel centres are at integers, so the image
    spans ``[-0.5, w - 0.5] x [-0.5, h - 0.5]``.
    """
    w = image_size[:, 0].astype(np.float64)[:, None, None]
    h = image_size[:, 1].astype(np.float64)[:, None, None]
    x, y = kp2d[..., 0], kp2d[..., 1]
    with np.errstate(invalid="ignore"):
        ok = (depth > 1e-3) & (x >= -0.5) & (x <= w - 0.5) & (y >= -0.5) & (y <= h - 0.5)
    return ok & np.isfinite(kp2d).all(-1) & np.isfinite(depth)


def detector_noise(kp2d_clean: np.ndarray, in_view: np.ndarray, cfg: NoiseConfig,
                   rng: np.random.Generator, names: tuple[str, ...] | None = None) -> Detections:
    """Apply the noise model (module docstring). ``kp2d_clean (C, T, K, 2)``, ``in_view (C, T, K)``;
    ``names`` (K,): the keypoint names, which the ``real`` model needs."""
    cfg.validate()
    shape = in_view.shape
    conf = cfg.conf_min + (1.0 - cfg.conf_min) * rng.beta(4.0, 1.3, size=shape)
    noise = rng.standard_normal(size=shape + (2,))
    dropped = in_view & (rng.random(size=shape) < cfg.drop)
    kept = in_view & ~dropped
    outlier = kept & (rng.random(size=shape) < cfg.outliers)
    angle = rng.uniform(0.0, 2.0 * np.pi, size=shape)
    radius = rng.uniform(OUTLIER_PX[0], OUTLIER_PX[1], size=shape)
    out_conf = rng.uniform(OUTLIER_CONF[0], OUTLIER_CONF[1], size=shape)

    clean = np.where(np.isfinite(kp2d_clean), kp2d_clean, 0.0).astype(np.float64)
    if cfg.model == "real":
        if names is None or len(names) != shape[-1]:
            raise ValueError("the real noise model needs the keypoint names")
        H = body_height_px(clean, in_view)[..., None]  # (C, T, 1)
        sigma = REAL_SIGMA_REL * REAL_CONF_REF * H / conf
        rate, mean_d = gross_error_rates(tuple(names))
        gross = kept & (rng.random(size=shape) < rate)
        g_angle = rng.uniform(0.0, 2.0 * np.pi, size=shape)
        g_radius = rng.exponential(1.0, size=shape) * mean_d * H
        g_shift = np.stack([np.cos(g_angle), np.sin(g_angle)], -1) * g_radius[..., None]
        xy = clean + noise * sigma[..., None] + np.where(gross[..., None], g_shift, 0.0)
        outlier = outlier | gross
    else:
        sigma = cfg.noise_px / conf
        xy = clean + noise * sigma[..., None]
    shift = np.stack([np.cos(angle), np.sin(angle)], -1) * radius[..., None]
    xy = np.where(outlier[..., None], clean + shift, xy)
    c = np.where(outlier, out_conf, conf)
    obs = np.concatenate([xy, c[..., None]], -1)
    obs = np.where(kept[..., None], obs, 0.0).astype(np.float32)
    sigma_used = np.where(kept & ~outlier, sigma, 0.0).astype(np.float32)
    swapped = None
    if cfg.swaps > 0:
        if names is None or len(names) != shape[-1]:
            raise ValueError("left/right swaps need the keypoint names")
        swapped = swap_runs(shape[0], shape[1], cfg.swaps, rng)
        obs = swap_sides(obs, swapped, tuple(names))
    return Detections(kp2d_obs=obs, dropped=dropped, outlier=outlier, sigma_px=sigma_used, swapped=swapped)


def swap_runs(C: int, T: int, rate: float, rng: np.random.Generator) -> np.ndarray:
    """``(C, T)`` bool: per camera, runs of :data:`SWAP_FRAMES` frames that start in each frame
    with probability ``rate``."""
    out = np.zeros((C, T), dtype=bool)
    starts = rng.random(size=(C, T)) < rate
    lengths = rng.integers(SWAP_FRAMES[0], SWAP_FRAMES[1] + 1, size=(C, T))
    for c, t in zip(*np.nonzero(starts)):
        out[c, t:t + lengths[c, t]] = True
    return out


def swap_sides(obs: np.ndarray, swapped: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """``obs (C, T, K, D)`` with every left/right pair of ``names`` exchanged where ``swapped (C, T)``."""
    return np.where(swapped[..., None, None], obs[..., side_permutation(names), :], obs)


FACE_AWAY_COS = -0.2
"""Nose and eyes are hidden when the face points more than ~100 degrees away from the camera."""
EAR_AWAY_COS = -0.5
"""An ear is hidden when it points more than 120 degrees away from the camera."""


def face_hidden(kp3d_w: np.ndarray, names: tuple[str, ...], centers_w: np.ndarray) -> np.ndarray:
    """Face keypoints on the far side of the head from each camera.

    ``kp3d_w (T, K, 3)`` keypoints of one format with ``names`` (K,), ``centers_w (C, T, 3)``
    camera centres -> ``(C, T, K)`` bool, True where hidden. The head centre is the ears'
    midpoint; the face direction points from it to the nose. Formats without nose and both
    ears hide nothing.
    """
    C, T = centers_w.shape[:2]
    hidden = np.zeros((C, T, len(names)), dtype=bool)
    if not all(n in names for n in ("nose", "left_ear", "right_ear")):
        return hidden
    nose, le, re = (kp3d_w[:, names.index(n)] for n in ("nose", "left_ear", "right_ear"))
    mid = 0.5 * (le + re)  # (T, 3)

    def cos(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) + 1e-12)

    to_cam = centers_w - mid[None]  # (C, T, 3)
    away = cos(nose - mid, to_cam) < FACE_AWAY_COS
    for n in ("nose", "left_eye", "right_eye"):
        if n in names:
            hidden[..., names.index(n)] = away
    for n, ear in (("left_ear", le), ("right_ear", re)):
        hidden[..., names.index(n)] = cos(ear - mid, to_cam) < EAR_AWAY_COS
    return hidden & np.isfinite(kp3d_w).all(-1).all(-1)[None, :, None]
