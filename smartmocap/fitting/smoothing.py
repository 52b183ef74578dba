"""Adaptive smoothing of the fitted joints: the target of the final stage's last step.

Why (measured, docs/DECISIONS.md "Adaptive smoothing"): what is left of a fit's jitter under a
fixed acceleration weight is white frame-to-frame noise of 2.5-5 mm on the joints (the
detections' noise passing through the data term), not seams or wrap-around. One fixed weight
cannot remove it everywhere: a person standing and waving has joint accelerations near 1 m/s^2, a
runner 14 m/s^2, and the smoothing right for the one blurs the other (a Gaussian filter of 1.5
frames lowers the first's error by a quarter and adds 60 % to the second's).

So each joint's trajectory is replaced by its maximum a posteriori estimate under two variances
measured on the trajectory itself (:func:`smooth_joints`):

- the noise: ``x_t = s_t + n_t`` with white ``n_t`` of per-axis std ``delta_j``, from the median
  norm of the third differences over the whole trajectory (:func:`joint_noise_std`; a white
  noise's third difference has per-axis std ``sqrt(20) delta``, and the motion's own third
  differences are small against it in most frames, so the median reads the noise);
- the motion: a Gaussian prior on the acceleration ``a_t = (s_{t+1} - 2 s_t + s_{t-1}) fps^2`` of
  per-axis variance ``sigma_t^2`` varying with time (:func:`motion_accel_var`: the squared
  acceleration of the trajectory low-passed by a Gaussian of ``lowpass_s`` seconds, averaged over
  ``window_s`` seconds and the three axes);

``s = argmin sum_t |s_t - x_t|^2 / delta^2 + strength * sum_t |a_t|^2 / sigma_t^2``, one symmetric
pentadiagonal solve per joint and axis (:func:`smooth_tracks`). A calm joint is smoothed hard, a
fast one barely. The final stage then fits the body to these joints (``fit.py``, the ``smooth``
stage: the joint target with the contact, ground and pose terms), so the body's parameters, feet
and contacts follow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solveh_banded
from scipy.ndimage import gaussian_filter1d, uniform_filter1d

CHI3_MEDIAN = 1.5381722
"""The median of the norm of a 3D standard Gaussian (chi distribution, 3 dof)."""


@dataclass
class SmoothConfig:
    """The adaptive smoothing of the fitted joints (module docstring)."""

    enabled: bool = True
    """Smooth the final motion (False: the optimizer's motion as it is)."""
    lowpass_s: float = 0.05
    """Width (Gaussian std, seconds) of the low-passed motion on which the accelerations are measured."""
    window_s: float = 0.5
    """Length (seconds) of the window over which the squared accelerations are averaged."""
    floor_mps2: float = 0.1
    """Least per-axis acceleration std (m/s^2) the prior assumes (a bound on the smoothing)."""
    strength: float = 1.0
    """Factor on the acceleration prior (1: the maximum a posteriori estimate under the measured variances)."""

    def validate(self) -> None:
        for name in ("lowpass_s", "window_s", "floor_mps2", "strength"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"smoothing.{name} must be a finite number > 0 (got {v!r})")


def joint_noise_std(joints_w: np.ndarray) -> np.ndarray:
    """Per-axis white-noise std of each joint: ``joints_w (T, J, 3)`` -> ``(J,)`` (0 with ``T < 4``)."""
    x = np.asarray(joints_w, np.float64)
    if x.shape[0] < 4:
        return np.zeros(x.shape[1])
    d3 = np.linalg.norm(np.diff(x, n=3, axis=0), axis=-1)  # (T-3, J)
    return np.median(d3, axis=0) / (CHI3_MEDIAN * math.sqrt(20.0))


def motion_accel_var(x: np.ndarray, fps: float, lowpass_s: float, window_s: float) -> np.ndarray:
    """The motion's local acceleration variance per track: ``x (T, D)`` -> ``(T - 2, D)``
    (units^2/s^4), the squared second difference of the track low-passed by a Gaussian of
    ``lowpass_s`` seconds, averaged over ``window_s`` seconds."""
    lp = gaussian_filter1d(np.asarray(x, np.float64), lowpass_s * fps, axis=0, mode="nearest")
    a2 = (np.diff(lp, n=2, axis=0) * fps**2) ** 2
    return uniform_filter1d(a2, max(1, int(round(window_s * fps))), axis=0, mode="nearest")


def smooth_tracks(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``argmin_s sum_t (s_t - x_t)^2 + sum_t w_t (s_{t+1} - 2 s_t + s_{t-1})^2`` of each column:
    ``x (T, D)``, ``w (T - 2, D)`` >= 0 -> ``(T, D)`` (one pentadiagonal solve per column; ``T < 3``
    comes back unchanged)."""
    x = np.asarray(x, np.float64)
    T = x.shape[0]
    out = x.copy()
    if T < 3:
        return out
    for d in range(x.shape[1]):
        wd = w[:, d]
        # I + D^T diag(w) D with D the (T-2, T) second difference (1, -2, 1), in upper band form
        diag = np.ones(T)
        diag[:-2] += wd
        diag[1:-1] += 4.0 * wd
        diag[2:] += wd
        off1 = np.zeros(T - 1)
        off1[:-1] -= 2.0 * wd
        off1[1:] -= 2.0 * wd
        ab = np.zeros((3, T))
        ab[0, 2:], ab[1, 1:], ab[2] = wd, off1, diag
        out[:, d] = solveh_banded(ab, x[:, d])
    return out


def smooth_joints(joints_w: np.ndarray, fps: float, cfg: SmoothConfig) -> tuple[np.ndarray, dict[str, float]]:
    """Each joint's trajectory smoothed (module docstring): ``joints_w (T, J, 3)`` -> ``(smoothed
    (T, J, 3), info)``; ``info``: the median measured noise (mm) and the mean move (mm)."""
    x = np.asarray(joints_w, np.float64)
    T, J, _ = x.shape
    if T < 4:
        return x.copy(), {"noise_mm": 0.0, "moved_mm": 0.0}
    delta = joint_noise_std(x)  # (J,)
    var = motion_accel_var(x.reshape(T, J * 3), fps, cfg.lowpass_s, cfg.window_s)
    var = np.maximum(var.reshape(T - 2, J, 3).mean(-1), cfg.floor_mps2**2)  # (T-2, J) per axis
    w = cfg.strength * delta**2 / var * fps**4  # (T-2, J): the prior on second differences, data weight 1
    s = smooth_tracks(x.reshape(T, J * 3), np.repeat(w, 3, axis=1)).reshape(T, J, 3)
    return s, {"noise_mm": 1000.0 * float(np.median(delta)),
               "moved_mm": 1000.0 * float(np.linalg.norm(s - x, axis=-1).mean())}

