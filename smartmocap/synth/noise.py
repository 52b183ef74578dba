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
- invisible or dropped keypoints are written as ``(0, 0, 0)``.

All randomness comes from the ``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OUTLIER_PX = (50.0, 200.0)
"""Range of an outlier's displacement from the true position, pixels."""
OUTLIER_CONF = (0.3, 0.7)
"""Range of an outlier's confidence."""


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

    def validate(self) -> None:
        """ValueError naming the first bad field."""
        if not np.isfinite(self.noise_px) or self.noise_px < 0:
            raise ValueError(f"noise_px must be >= 0, got {self.noise_px}")
        for name in ("drop", "outliers"):
            v = getattr(self, name)
            if not (0.0 <= v < 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1), got {v}")
        if not (0.0 < self.conf_min <= 1.0):
            raise ValueError(f"conf_min must be in (0, 1], got {self.conf_min}")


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
                   rng: np.random.Generator) -> Detections:
    """Apply the noise model (module docstring). ``kp2d_clean (C, T, K, 2)``, ``in_view (C, T, K)``."""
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
    sigma = cfg.noise_px / conf
    xy = clean + noise * sigma[..., None]
    shift = np.stack([np.cos(angle), np.sin(angle)], -1) * radius[..., None]
    xy = np.where(outlier[..., None], clean + shift, xy)
    c = np.where(outlier, out_conf, conf)
    obs = np.concatenate([xy, c[..., None]], -1)
    obs = np.where(kept[..., None], obs, 0.0).astype(np.float32)
    sigma_used = np.where(kept & ~outlier, sigma, 0.0).astype(np.float32)
    return Detections(kp2d_obs=obs, dropped=dropped, outlier=outlier, sigma_px=sigma_used)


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
