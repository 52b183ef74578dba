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
  ``window_s`` seconds and the three axes, less what the noise itself puts there,
  :func:`noise_accel_gain` ``* delta_j^2``: the low-pass does not remove all of a 2-5 mm noise, and
  on a person standing still that remainder is most of the measured acceleration; the fitted
  joints' error is not white but mostly between 1 and 6 Hz, which the low-pass must hold back
  too, so it is 0.075 s wide, at the cost of smoothing motion faster than about 3 Hz a little);
- a foot in contact (the fit's contact labels): between two contact frames its step gets a
  heavy-tailed (Student-t) prior of scale ``planted_speed``, the planted steps' law measured on
  mocap, so a planted foot stays put instead of drifting with the slow part of the noise, and a
  foot that rolls or pivots while labelled in contact still moves;

``s = argmin sum_t |s_t - x_t|^2 / delta^2 + strength * sum_t |a_t|^2 / sigma_t^2`` (+ the planted
steps' term), one symmetric
pentadiagonal solve per joint and axis (:func:`smooth_tracks`). A calm joint is smoothed hard, a
fast one barely. The final stage then fits the body to these joints (``fit.py``, the ``smooth``
stage: the joint target with the contact and ground terms, each joint turned by its own small
rotation after the decoded pose, ``problem.py`` ``pose_res``, so the body reaches the target the
pose latent alone stops short of), so the body's parameters, feet and contacts follow. That fit
starts from the body's parameters smoothed the same way (:func:`smooth_state`, each frame as its
typical joint asks): a fit that stops short
of its target leaves part of the distance it started from, so it must start from a smooth body,
or the rest of the start's jitter stays in the motion (docs/DECISIONS.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.linalg import solveh_banded
from scipy.ndimage import gaussian_filter1d, uniform_filter1d

from smartmocap.data.amass import CONTACT_INDEX
from smartmocap.fitting.state import State
from smartmocap.geometry.rotations import matrix_to_rot6d, rot6d_to_matrix

CHI3_MEDIAN = 1.5381722
"""The median of the norm of a 3D standard Gaussian (chi distribution, 3 dof)."""


@dataclass
class SmoothConfig:
    """The adaptive smoothing of the fitted joints (module docstring)."""

    enabled: bool = True
    """Smooth the final motion (False: the optimizer's motion as it is)."""
    lowpass_s: float = 0.075
    """Width (Gaussian std, seconds) of the low-passed motion on which the accelerations are
    measured. The fitted joints' error is not white: most of it lies between 1 and 6 Hz, and a
    narrower low-pass counts it as motion (calm joints are smoothed too little); a wider one
    underestimates fast motion's accelerations (a punch is smoothed too much). 0.075 s was chosen
    on development scenes of dataset-1 clips, never the benchmark's (docs/DECISIONS.md "The
    smoothing's low-pass"); 0.05, the value of earlier versions."""
    window_s: float = 0.5
    """Length (seconds) of the window over which the squared accelerations are averaged."""
    floor_mps2: float = 0.1
    """Least per-axis acceleration std (m/s^2) the prior assumes (a bound on the smoothing)."""
    strength: float = 1.0
    """Factor on the acceleration prior (1: the maximum a posteriori estimate under the measured variances)."""
    subtract_noise: bool = True
    """Take the measured noise's share out of the measured accelerations (module docstring; False:
    the accelerations as measured, the smoothing of earlier versions)."""
    planted_speed: float = 0.0025
    """Scale (m/s, per axis) of the speed of a foot in contact that the smoothing assumes between
    two contact frames (:func:`smooth_joints`; 0: no such prior). Measured on the bundled training
    mocap (250 clips, the fit's contact rule on the truth): the planted steps follow a Student-t of
    0.9 degrees of freedom and scale 0.0025 m/s (median 0.26 cm/s, but 5 % above 4.6 cm/s: a
    planted foot mostly stands still and sometimes rolls or pivots)."""
    planted_dof: float = 1.0
    """Degrees of freedom of that Student-t (1: Cauchy, the measured 0.9 rounded; ``.inf``: a
    Gaussian of std ``planted_speed``). Heavy tails hold a still foot to a fraction of a millimetre
    and let a rolling one go; solved by reweighting (``planted_iters``)."""
    planted_margin: int = 1
    """Frames added to each end of a contact run for the planted prior. The fit's contact rule
    (``fitting/ground.py``: slower than 0.6 m/s by central differences, the sole within 3 cm)
    labels a landing foot a frame late and a lifting one a frame early, and the acceleration prior
    then rounds off the foot's stop: on development walks the fitted feet skated 26-87 cm/s in
    those edge frames against the truth's 12-22 (docs/DECISIONS.md "The edges of a contact"). 0:
    the labels as they are."""
    planted_iters: int = 6
    """Reweighting rounds of the planted prior (iteratively reweighted least squares from a
    planted start, every labelled step weighed as zero; 1 with a Gaussian)."""
    smooth_start: bool = True
    """Start the body's fit to the smoothed joints from its parameters smoothed (:func:`smooth_state`)."""

    def validate(self) -> None:
        for name in ("lowpass_s", "window_s", "floor_mps2", "strength", "planted_speed"):
            v, zero_ok = getattr(self, name), name == "planted_speed"
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 or zero_ok and v == 0)):
                raise ValueError(f"smoothing.{name} must be a finite number {'>=' if zero_ok else '>'} 0 (got {v!r})")
        v = self.planted_dof
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and not math.isnan(v) and v > 0):
            raise ValueError(f"smoothing.planted_dof must be a number > 0, or .inf for a Gaussian (got {v!r})")
        v = self.planted_iters
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"smoothing.planted_iters must be an integer >= 1 (got {v!r})")
        v = self.planted_margin
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"smoothing.planted_margin must be an integer >= 0 (got {v!r})")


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


def noise_accel_gain(fps: float, lowpass_s: float) -> float:
    """What a unit white noise puts into :func:`motion_accel_var`: the per-axis variance of its
    second difference times ``fps^2`` after the Gaussian low-pass of ``lowpass_s`` seconds
    (1/s^4; a noise of std ``delta`` adds ``gain * delta^2``)."""
    sigma = lowpass_s * fps
    n = 2 * int(math.ceil(4.0 * sigma)) + 5
    impulse = np.zeros(n)
    impulse[n // 2] = 1.0
    k = np.diff(gaussian_filter1d(impulse, sigma, mode="constant"), n=2) * fps**2  # the filter's taps
    return float((k * k).sum())


def smoothing_weights(joints_w: np.ndarray, fps: float, cfg: SmoothConfig) -> tuple[np.ndarray, np.ndarray]:
    """The prior's weight on each joint's second differences against its data weight 1 (module
    docstring): ``joints_w (T, J, 3)``, ``T >= 4`` -> ``(w (T - 2, J), delta (J,))``, ``w = strength
    delta^2 / sigma_t^2 * fps^4``, ``delta`` the per-axis noise std (m)."""
    x = np.asarray(joints_w, np.float64)
    T, J, _ = x.shape
    delta = joint_noise_std(x)  # (J,)
    var = motion_accel_var(x.reshape(T, J * 3), fps, cfg.lowpass_s, cfg.window_s).reshape(T - 2, J, 3).mean(-1)
    if cfg.subtract_noise:
        var = var - noise_accel_gain(fps, cfg.lowpass_s) * delta**2
    var = np.maximum(var, cfg.floor_mps2**2)  # (T-2, J) per axis
    return cfg.strength * delta**2 / var * fps**4, delta


def smooth_tracks(x: np.ndarray, w: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
    """``argmin_s sum_t (s_t - x_t)^2 + sum_t w_t (s_{t+1} - 2 s_t + s_{t-1})^2 + sum_t v_t (s_{t+1} - s_t)^2``
    of each column: ``x (T, D)``, ``w (T - 2, D)`` >= 0, ``v (T - 1, D)`` >= 0 (None: 0) -> ``(T, D)``
    (one pentadiagonal solve per column; ``T < 3`` comes back unchanged)."""
    x = np.asarray(x, np.float64)
    T = x.shape[0]
    out = x.copy()
    if T < 3:
        return out
    for d in range(x.shape[1]):
        wd = w[:, d]
        # I + D2^T diag(w) D2 + D1^T diag(v) D1, D2 the (T-2, T) second difference (1, -2, 1) and
        # D1 the (T-1, T) first difference (-1, 1), in upper band form
        diag = np.ones(T)
        diag[:-2] += wd
        diag[1:-1] += 4.0 * wd
        diag[2:] += wd
        off1 = np.zeros(T - 1)
        off1[:-1] -= 2.0 * wd
        off1[1:] -= 2.0 * wd
        if v is not None:
            vd = v[:, d]
            diag[:-1] += vd
            diag[1:] += vd
            off1 -= vd
        ab = np.zeros((3, T))
        ab[0, 2:], ab[1, 1:], ab[2] = wd, off1, diag
        out[:, d] = solveh_banded(ab, x[:, d])
    return out


def planted_weights(steps: np.ndarray, delta: np.ndarray, scale: float, dof: float) -> np.ndarray:
    """The reweighted least-squares weight of each planted step under a Student-t prior, against
    a data weight 1: ``steps (..., D)`` the current steps (m), ``delta (D,)`` (or broadcastable) the
    noise's per-axis std (m), ``scale`` the prior's scale (m per frame), ``dof`` its degrees of
    freedom (``inf``: a Gaussian of std ``scale``) -> ``(..., D)``.

    The data term is ``(s - x)^2 / (2 delta^2)``, the prior's ``(dof + 1) / 2 log(1 + r^2 / (dof
    scale^2))``; its quadratic majorizer at ``r`` has the weight ``(dof + 1) / (dof scale^2 + r^2)``
    on ``r^2 / 2``, i.e. ``delta^2 (dof + 1) / (dof scale^2 + r^2)`` against the data's 1. A still
    foot's step (``r`` near 0) gets the full weight, a foot that clearly moves (``r >> scale``)
    next to none."""
    d2 = np.asarray(delta, np.float64) ** 2
    if math.isinf(dof):
        return np.broadcast_to(d2 / scale**2, np.shape(steps)).copy()
    return d2 * (dof + 1.0) / (dof * scale**2 + np.asarray(steps, np.float64) ** 2)


def widen_runs(labels: np.ndarray, margin: int) -> np.ndarray:
    """``labels (T, P)`` bool -> the same with every run of True extended by ``margin`` frames at
    each end (clipped to the sequence)."""
    c = np.asarray(labels, bool)
    out = c.copy()
    for m in range(1, min(int(margin), max(len(c) - 1, 0)) + 1):
        out[m:] |= c[:-m]
        out[:-m] |= c[m:]
    return out


def smooth_joints(joints_w: np.ndarray, fps: float, cfg: SmoothConfig, contacts: np.ndarray | None = None
                  ) -> tuple[np.ndarray, dict[str, float]]:
    """Each joint's trajectory smoothed (module docstring): ``joints_w (T, J, 3)`` -> ``(smoothed
    (T, J, 3), info)``; ``info``: the median measured noise (mm) and the mean move (mm); with
    planted steps, how many (``planted_steps``) and the share the prior held (``planted_held``:
    the steps where it weighs at least half its full weight on every axis, ``|step| <= sqrt(dof)
    scale``; the rest it let go as a foot that rolls or slides).
    ``contacts (T, 4)`` bool: the contact joints' labels (``data/amass.py`` ``CONTACT_INDEX``
    order, ``fitting/ground.py``), each run widened by ``cfg.planted_margin`` frames
    (:func:`widen_runs`); between two frames in contact a joint's step gets the prior of
    a planted foot (a Student-t of scale ``cfg.planted_speed`` and ``cfg.planted_dof`` degrees of
    freedom per axis, :func:`planted_weights`, solved by ``cfg.planted_iters`` reweighted solves
    of the contact joints' tracks from a planted start), so a foot standing still does
    not wander with the slow part of the noise, which no acceleration prior removes, and a foot
    that rolls while labelled in contact is let go."""
    x = np.asarray(joints_w, np.float64)
    T, J, _ = x.shape
    if T < 4:
        return x.copy(), {"noise_mm": 0.0, "moved_mm": 0.0}
    w, delta = smoothing_weights(x, fps, cfg)  # (T-2, J), (J,)
    s = smooth_tracks(x.reshape(T, J * 3), np.repeat(w, 3, axis=1)).reshape(T, J, 3)
    info: dict[str, float] = {}
    if contacts is not None and cfg.planted_speed > 0:
        c = widen_runs(np.asarray(contacts, bool)[:T], cfg.planted_margin)
        both = c[1:] & c[:-1]  # (T-1, 4)
        feet = [(k, j) for k, j in enumerate(CONTACT_INDEX) if j < J and both[:, k].any()]
        if feet:
            cols = np.array([j for _, j in feet])
            mask = np.repeat(both[:, [k for k, _ in feet]], 3, axis=1)  # (T-1, 3F) the planted steps
            xf = x[:, cols].reshape(T, -1)  # (T, 3F)
            wf = np.repeat(w[:, cols], 3, axis=1)
            d_f = np.repeat(delta[cols], 3)
            step = cfg.planted_speed / fps  # the prior's scale per frame (m)
            r = np.zeros((T - 1, 3 * len(feet)))  # the first round weighs zero steps: a labelled foot starts planted
            for _ in range(1 if math.isinf(cfg.planted_dof) else cfg.planted_iters):
                sf = smooth_tracks(xf, wf, mask * planted_weights(r, d_f, step, cfg.planted_dof))  # (T, 3F)
                r = np.diff(sf, axis=0)
            s[:, cols] = sf.reshape(T, len(feet), 3)
            held = (r**2 <= (step**2 if math.isinf(cfg.planted_dof) else cfg.planted_dof * step**2))  # (T-1, 3F)
            held = held.reshape(T - 1, len(feet), 3).all(-1)[mask[:, ::3]]
            info["planted_steps"], info["planted_held"] = int(held.size), round(float(held.mean()), 4)
    info.update(noise_mm=1000.0 * float(np.median(delta)), moved_mm=1000.0 * float(np.linalg.norm(s - x, axis=-1).mean()))
    return s, info


def smooth_state(state: State, joints_w: np.ndarray, fps: float, cfg: SmoothConfig) -> State:
    """A one-problem ``state`` with its root translation, root orientation (its 6D representation,
    made a rotation again) and pose latent smoothed, each frame by the median of its joints'
    weights (:func:`smoothing_weights` of the state's own joints ``joints_w (T, J, 3)``): every
    parameter moves many joints, and a frame is smoothed as its typical joint asks; the fit to the
    smoothed joints that starts here gives a fast joint (a waving hand) its detail back. Shape and
    cameras unchanged; fewer than 4 frames: ``state`` itself."""
    T = int(state.lengths[0]) if state.lengths else state.transl.shape[1]
    if state.transl.shape[0] != 1:
        raise ValueError(f"smooth_state takes a one-problem state (got {state.transl.shape[0]} problems)")
    if T < 4:
        return state
    w, _ = smoothing_weights(np.asarray(joints_w, np.float64)[:T], fps, cfg)
    w_t = np.median(w, axis=1)  # (T-2,)

    def smoothed(x: torch.Tensor) -> torch.Tensor:  # (1, L, D) -> (1, L, D), the first T frames smoothed
        out = x.detach().clone()
        xs = x[0, :T].detach().cpu().double().numpy()
        s = smooth_tracks(xs, np.repeat(w_t[:, None], xs.shape[1], axis=1))
        out[0, :T] = torch.as_tensor(s, dtype=x.dtype, device=x.device)
        return out

    d6 = smoothed(matrix_to_rot6d(state.global_orient))
    return replace(state, transl=smoothed(state.transl), global_orient=rot6d_to_matrix(d6),
                   pose_z=smoothed(state.pose_z))
