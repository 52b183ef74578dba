"""The adaptive smoothing of the fitted joints (smartmocap/fitting/smoothing.py)."""

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from smartmocap.data.amass import CONTACT_INDEX
from smartmocap.fitting import energies as E
from smartmocap.fitting.config import FitConfig
from smartmocap.fitting.smoothing import (
    SmoothConfig,
    joint_noise_std,
    motion_accel_var,
    noise_accel_gain,
    planted_weights,
    smooth_joints,
    smooth_state,
    smooth_tracks,
    smoothing_weights,
    widen_runs,
)
from smartmocap.fitting.state import State

FPS = 30.0


def _rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def test_joint_noise_std_reads_white_noise_under_smooth_motion():
    rng = np.random.default_rng(0)
    t = np.arange(3000) / FPS
    motion = np.stack([0.3 * np.sin(2 * math.pi * 0.5 * t), 0.5 * t, 0.1 * t**2], -1)[:, None]  # (T, 1, 3)
    x = np.concatenate([motion, motion + rng.normal(0.0, 0.004, motion.shape)], 1)  # (T, 2, 3)
    got = joint_noise_std(x)
    assert got[0] < 1e-4  # smooth motion alone: next to nothing
    assert got[1] == pytest.approx(0.004, rel=0.05)
    assert joint_noise_std(x[:3]).tolist() == [0.0, 0.0]


def test_motion_accel_var_reads_the_motion_not_the_noise():
    """Free fall reads 9.81^2; a calm track under 4 mm of white noise reads far below the noise's
    own raw acceleration, a fast one reads its own acceleration."""
    t = np.arange(200) / FPS
    var = motion_accel_var((0.5 * 9.81 * t**2)[:, None], FPS, 0.05, 0.5)
    assert var.shape == (198, 1) and np.median(var) == pytest.approx(9.81**2, rel=1e-3)
    rng = np.random.default_rng(0)
    t = np.arange(600) / FPS
    calm = 0.01 * np.sin(2 * math.pi * 0.3 * t)
    fast = 0.15 * np.sin(2 * math.pi * 2.0 * t)  # RMS acceleration 16.7 m/s^2
    noise = rng.normal(0.0, 0.004, (600, 2))
    var = motion_accel_var(np.stack([calm, fast], -1) + noise, FPS, 0.05, 0.5)
    raw = np.mean((np.diff(noise[:, 0], 2) * FPS**2) ** 2)
    assert np.median(var[:, 0]) < 0.02 * raw
    assert math.sqrt(np.median(var[:, 1])) == pytest.approx(16.7, rel=0.25)


def test_smooth_tracks_is_the_penalized_least_squares_solution():
    rng = np.random.default_rng(2)
    T = 30
    x = rng.normal(size=(T, 2))
    w = np.abs(rng.normal(size=(T - 2, 2))) * 5.0
    got = smooth_tracks(x, w)
    D = np.zeros((T - 2, T))
    for t in range(T - 2):
        D[t, t:t + 3] = (1.0, -2.0, 1.0)
    for d in range(2):
        ref = np.linalg.solve(np.eye(T) + D.T @ np.diag(w[:, d]) @ D, x[:, d])
        assert np.allclose(got[:, d], ref, atol=1e-10)
    assert np.allclose(smooth_tracks(x, np.zeros_like(w)), x)
    lin = np.stack([np.arange(T) * 0.1, np.full(T, 2.0)], -1)
    assert np.allclose(smooth_tracks(lin, w), lin, atol=1e-10)  # straight lines cost nothing
    assert np.array_equal(smooth_tracks(x[:2], w[:0]), x[:2])


def _calm_and_swing(hz: float) -> np.ndarray:
    """``(300, 2, 3)``: a standing person's hip and a hand swinging 15 cm at ``hz``."""
    t = np.arange(300) / FPS
    calm = np.stack([0.01 * np.sin(2 * math.pi * 0.3 * t), 0 * t, 0.9 + 0 * t], -1)
    fast = np.stack([0.15 * np.sin(2 * math.pi * hz * t), 0.05 * np.cos(2 * math.pi * hz * t), 0.1 + 0 * t], -1)
    return np.stack([calm, fast], 1)


def test_smooth_joints_adapts_to_the_motion():
    """A calm joint is smoothed hard, a fast one kept: both nearer the truth than the noisy input."""
    rng = np.random.default_rng(1)
    truth = _calm_and_swing(2.5)  # (T, 2, 3)
    noise = rng.normal(0.0, 0.004, truth.shape)
    out, info = smooth_joints(truth + noise, FPS, SmoothConfig())
    err_in = [_rms(noise[:, j]) for j in range(2)]
    err_out = [_rms(out[:, j] - truth[:, j]) for j in range(2)]
    assert err_out[0] < 0.25 * err_in[0]
    assert err_out[1] < 0.8 * err_in[1]
    assert np.sqrt(2) * _rms(out[:, 1, 0]) == pytest.approx(0.15, rel=0.03)  # the fast swing kept
    jerk = lambda x: _rms(np.diff(x, 3, axis=0))  # noqa: E731
    assert jerk(out[:, 0]) < 0.1 * jerk(noise[:, 0])
    assert info["noise_mm"] == pytest.approx(4.0, rel=0.4) and info["moved_mm"] > 0
    # the low-pass's limit (docs/DECISIONS.md "The smoothing's low-pass"): a 3 Hz swing comes out as
    # noisy as it went in and 5 % flatter; 0.05 s, the earlier low-pass, kept it better
    truth3 = _calm_and_swing(3.0)
    at3, _ = smooth_joints(truth3 + noise, FPS, SmoothConfig())
    assert _rms(at3[:, 1] - truth3[:, 1]) < 1.05 * err_in[1]
    assert np.sqrt(2) * _rms(at3[:, 1, 0]) == pytest.approx(0.15, rel=0.06)
    narrow, _ = smooth_joints(truth3 + noise, FPS, SmoothConfig(lowpass_s=0.05))
    assert _rms(narrow[:, 1] - truth3[:, 1]) < 0.85 * err_in[1]
    assert np.sqrt(2) * _rms(narrow[:, 1, 0]) == pytest.approx(0.15, rel=0.05)
    # stronger: smoother; too short: unchanged
    harder, _ = smooth_joints(truth + noise, FPS, SmoothConfig(strength=100.0))
    assert jerk(harder[:, 1]) < jerk(out[:, 1])
    same, info3 = smooth_joints(truth[:3], FPS, SmoothConfig())
    assert np.array_equal(same, truth[:3]) and info3["moved_mm"] == 0.0


def test_joint_target_energy():
    j = torch.zeros(1, 4, 2, 3, dtype=torch.float64)
    target = j.clone()
    target[0, 1, 0] = torch.tensor([0.0, 0.3, 0.4], dtype=torch.float64)  # 0.5 m away: 0.25 m^2
    assert float(E.joint_target(j, target)) == pytest.approx(0.25 / 8)
    assert float(E.joint_target(target, target)) == 0.0
    with pytest.raises(ValueError, match="joints must be"):
        E.joint_target(j[..., :2], target[..., :2])


def test_smooth_config_is_validated_with_the_fit_config():
    with pytest.raises(ValueError, match="smoothing.window_s"):
        SmoothConfig(window_s=0.0).validate()
    cfg = FitConfig()
    cfg.smoothing = SmoothConfig(strength=-1.0)
    with pytest.raises(Exception, match="smoothing.strength"):
        cfg.validate()


def test_noise_accel_gain_is_the_filtered_noise_variance():
    """A white noise of std delta puts gain * delta^2 into the measured acceleration variance."""
    gain = noise_accel_gain(FPS, 0.05)
    rng = np.random.default_rng(3)
    noise = rng.normal(0.0, 0.003, (20000, 1))
    var = motion_accel_var(noise, FPS, 0.05, 0.5)
    assert np.mean(var[100:-100]) == pytest.approx(gain * 0.003**2, rel=0.05)
    # a wider low-pass lets less of the noise through
    assert noise_accel_gain(FPS, 0.1) < 0.2 * gain


def test_smoothing_weights_subtract_the_noise():
    """A joint standing still under noise: with the noise taken out its measured acceleration is
    at the floor (the strongest smoothing) in a good share of the frames and the smoothing is
    several times stronger than without it, where the noise reads as motion."""
    rng = np.random.default_rng(4)
    x = np.full((300, 1, 3), 0.9) + rng.normal(0.0, 0.003, (300, 1, 3))
    cfg = SmoothConfig(lowpass_s=0.05)  # a narrow low-pass, which lets much of the noise through
    w, delta = smoothing_weights(x, FPS, cfg)
    w_raw, _ = smoothing_weights(x, FPS, replace(cfg, subtract_noise=False))
    assert w.shape == (298, 1) and delta[0] == pytest.approx(0.003, rel=0.1)
    floor_w = delta[0] ** 2 / cfg.floor_mps2**2 * FPS**4
    assert w.max() == pytest.approx(floor_w, rel=1e-9) and np.isclose(w, floor_w).mean() > 0.3
    assert np.median(w) > 5.0 * np.median(w_raw)
    # a fast joint's weight is its motion's, with or without the noise's share taken out
    t = np.arange(300) / FPS
    fast = np.stack([0.15 * np.sin(2 * math.pi * 2.0 * t), 0 * t, 0 * t], -1)[:, None] + rng.normal(0.0, 0.003, (300, 1, 3))
    wf, _ = smoothing_weights(fast, FPS, cfg)
    wf_raw, _ = smoothing_weights(fast, FPS, replace(cfg, subtract_noise=False))
    assert np.median(wf) < 0.01 * floor_w
    assert np.median(wf) == pytest.approx(np.median(wf_raw), rel=0.05)


def _state(T: int, rng: np.random.Generator) -> State:
    from smartmocap.geometry.rotations import axis_angle_to_matrix
    aa = torch.as_tensor(rng.normal(0.0, 0.02, (1, T, 3)) + np.array([0.0, 0.0, 1.0]))
    return State(global_orient=axis_angle_to_matrix(aa), body_pose=torch.eye(3, dtype=torch.float64).expand(1, T, 21, 3, 3),
                 pose_z=torch.as_tensor(rng.normal(0.0, 0.05, (1, T, 4))),
                 transl=torch.as_tensor(np.array([0.5, 0.2, 0.9]) + rng.normal(0.0, 0.003, (1, T, 3))),
                 betas=torch.zeros(1, 10, dtype=torch.float64),
                 R_w2c=torch.eye(3, dtype=torch.float64).expand(1, 2, T, 3, 3).clone(),
                 t_w2c=torch.zeros(1, 2, T, 3, dtype=torch.float64), starts=[0], lengths=[T])


def test_smooth_state_smooths_each_frame_as_its_typical_joint_asks():
    rng = np.random.default_rng(5)
    T = 120
    state = _state(T, rng)
    still = np.full((T, 5, 3), 0.9) + rng.normal(0.0, 0.003, (T, 5, 3))  # five calm joints
    out = smooth_state(state, still, FPS, SmoothConfig())
    jerk = lambda x: float(np.abs(np.diff(np.asarray(x), 3, axis=-2)).mean())  # noqa: E731
    assert jerk(out.transl[0]) < 0.1 * jerk(state.transl[0])
    assert jerk(out.pose_z[0]) < 0.1 * jerk(state.pose_z[0])
    R = out.global_orient[0]
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=R.dtype).expand_as(R), atol=1e-10)
    assert torch.allclose(torch.linalg.det(R), torch.ones(T, dtype=R.dtype))
    # the mean pose stays where it was; shape and cameras are untouched
    assert torch.allclose(out.transl.mean(1), state.transl.mean(1), atol=1e-3)
    assert out.betas is state.betas and out.R_w2c is state.R_w2c
    # one fast joint (a waving hand) of five: still smoothed; three of five: held
    t = np.arange(T) / FPS
    wave = 0.3 * np.sin(2 * math.pi * 2.5 * t)
    one = still.copy()
    one[:, 4, 0] += wave
    three = still.copy()
    three[:, 2:, 0] += wave[:, None]
    assert jerk(smooth_state(state, one, FPS, SmoothConfig()).transl[0]) < 0.1 * jerk(state.transl[0])
    narrow = SmoothConfig(lowpass_s=0.05)  # the low-pass this check was written for
    assert jerk(smooth_state(state, three, FPS, narrow).transl[0]) > 0.5 * jerk(state.transl[0])
    # the default's wider low-pass reads the waving joints' motion a little lower (measured 0.49)
    assert jerk(smooth_state(state, three, FPS, SmoothConfig()).transl[0]) > 0.4 * jerk(state.transl[0])
    # too short: the state itself; several problems: refused
    short = _state(3, rng)
    assert smooth_state(short, still[:3], FPS, SmoothConfig()) is short
    two = replace(state, transl=state.transl.expand(2, T, 3))
    with pytest.raises(ValueError, match="one-problem"):
        smooth_state(two, still, FPS, SmoothConfig())


def test_smooth_tracks_with_steps_is_the_penalized_least_squares_solution():
    rng = np.random.default_rng(6)
    T = 25
    x = rng.normal(size=(T, 2))
    w = np.abs(rng.normal(size=(T - 2, 2)))
    v = np.abs(rng.normal(size=(T - 1, 2))) * 3.0
    D2 = np.zeros((T - 2, T))
    for t in range(T - 2):
        D2[t, t:t + 3] = (1.0, -2.0, 1.0)
    D1 = np.zeros((T - 1, T))
    for t in range(T - 1):
        D1[t, t:t + 2] = (-1.0, 1.0)
    got = smooth_tracks(x, w, v)
    for d in range(2):
        A = np.eye(T) + D2.T @ np.diag(w[:, d]) @ D2 + D1.T @ np.diag(v[:, d]) @ D1
        assert np.allclose(got[:, d], np.linalg.solve(A, x[:, d]), atol=1e-10)
    assert np.allclose(smooth_tracks(x, w, np.zeros_like(v)), smooth_tracks(x, w))


def test_a_planted_foot_stays_put():
    """A foot standing still whose noise has a slow part: with its contact frames labelled it
    stays near its place; unlabelled joints and the other frames are smoothed as before."""
    rng = np.random.default_rng(7)
    T = 150
    slow = np.cumsum(rng.normal(0.0, 0.0004, (T, 22, 3)), axis=0)  # a random walk: slow wander
    x = np.full((T, 22, 3), 0.1) + slow + rng.normal(0.0, 0.003, (T, 22, 3))
    contacts = np.zeros((T, 4), bool)
    contacts[:, 0] = True  # CONTACT_INDEX[0]: the left ankle, planted all along
    cfg = SmoothConfig()
    free, _ = smooth_joints(x, FPS, cfg)
    held, _ = smooth_joints(x, FPS, cfg, contacts)
    j = CONTACT_INDEX[0]
    speed = lambda s: float(np.linalg.norm(np.diff(s[:, j], axis=0), axis=-1).mean() * FPS)  # noqa: E731
    assert speed(held) < 0.8 * speed(free)
    assert speed(held) < 0.01
    # a stronger belief in the plant holds it harder
    firm, _ = smooth_joints(x, FPS, SmoothConfig(planted_speed=0.0005), contacts)
    assert speed(firm) < 0.5 * speed(held)
    # the heavy tail holds a still foot harder than a Gaussian of the old default's 0.02 m/s
    gauss, _ = smooth_joints(x, FPS, SmoothConfig(planted_speed=0.02, planted_dof=math.inf), contacts)
    assert speed(held) < 0.5 * speed(gauss)
    assert smooth_joints(x, FPS, cfg, contacts)[1]["planted_held"] > 0.95
    others = [k for k in range(22) if k != j]
    assert np.allclose(held[:, others], free[:, others])
    off, _ = smooth_joints(x, FPS, SmoothConfig(planted_speed=0.0), contacts)
    assert np.allclose(off, free)
    with pytest.raises(ValueError, match="planted_speed"):
        SmoothConfig(planted_speed=-1.0).validate()
    with pytest.raises(ValueError, match="planted_dof"):
        SmoothConfig(planted_dof=0.0).validate()
    with pytest.raises(ValueError, match="planted_iters"):
        SmoothConfig(planted_iters=0).validate()


def test_planted_weights_known_values():
    """The Student-t's reweighting: full weight (dof + 1) delta^2 / (dof scale^2) at a zero step,
    halved where the step is sqrt(dof + ...) scale, the Gaussian's delta^2 / scale^2 with dof inf."""
    delta, scale = 0.003, 0.0001
    w = planted_weights(np.array([0.0, scale, 10 * scale]), delta, scale, 1.0)
    assert np.allclose(w, [2 * delta**2 / scale**2, delta**2 / scale**2, 2 * delta**2 / (101 * scale**2)])
    w4 = planted_weights(np.array([0.0, 2 * scale]), delta, scale, 4.0)
    assert np.allclose(w4, [5 * delta**2 / (4 * scale**2), 5 * delta**2 / (8 * scale**2)])
    g = planted_weights(np.array([0.0, 0.1]), delta, scale, math.inf)
    assert np.allclose(g, delta**2 / scale**2)


def test_a_rolling_foot_labelled_in_contact_is_let_go():
    """A foot labelled in contact that clearly moves (a toe rolling at 0.3 m/s for half a second)
    follows its data under the heavy-tailed prior; a Gaussian of the same scale would pin it."""
    rng = np.random.default_rng(3)
    T = 90
    t = np.arange(T) / FPS
    path = np.where(t < 1.0, 0.0, np.minimum(t - 1.0, 0.5) * 0.3)  # still, then 15 cm in 0.5 s, then still
    x = np.zeros((T, 22, 3))
    x[:, :, 0] = path[:, None]
    x = x + rng.normal(0.0, 0.002, x.shape)
    contacts = np.zeros((T, 4), bool)
    contacts[:, 1] = True  # the left toe labelled in contact all along
    j = CONTACT_INDEX[1]
    heavy, _ = smooth_joints(x, FPS, SmoothConfig(), contacts)
    gauss, _ = smooth_joints(x, FPS, SmoothConfig(planted_dof=math.inf), contacts)
    _, info = smooth_joints(x, FPS, SmoothConfig(), contacts)
    # 89 steps labelled: the 15 of the roll (and a few at its ends) let go, the still ones held
    assert info["planted_steps"] == T - 1 and 0.6 < info["planted_held"] < 0.9
    err = lambda s: float(np.abs(s[:, j, 0] - path).max())  # noqa: E731
    assert err(heavy) < 0.03
    assert err(gauss) > 0.05
    still = t < 0.9  # and where it stands, it stands
    assert float(np.abs(np.diff(heavy[still, j], axis=0)).max()) < 0.0005


def test_widen_runs_known_values():
    c = np.array([0, 0, 1, 1, 0, 0, 0, 1, 0], bool)[:, None]
    assert widen_runs(c, 0)[:, 0].astype(int).tolist() == [0, 0, 1, 1, 0, 0, 0, 1, 0]
    assert widen_runs(c, 1)[:, 0].astype(int).tolist() == [0, 1, 1, 1, 1, 0, 1, 1, 1]  # clipped at the end
    assert widen_runs(c, 2)[:, 0].all()
    two = np.stack([c[:, 0], np.zeros(9, bool)], 1)
    assert not widen_runs(two, 3)[:, 1].any()  # each column on its own
    with pytest.raises(ValueError, match="planted_margin"):
        SmoothConfig(planted_margin=-1).validate()
    with pytest.raises(ValueError, match="planted_margin"):
        SmoothConfig(planted_margin=True).validate()


def test_a_landing_foot_labelled_late_is_held_from_its_first_still_frame():
    """A foot that stops dead at frame 40 and stays, its contact labelled from frame 42 on (the
    fit's rule labels a landing late): with the default margin the smoothed foot moves less over
    frames 40-42 than with the labels as they are, and it is still for the rest of the plant."""
    rng = np.random.default_rng(11)
    T = 90
    path = np.minimum(np.arange(T), 40) * 0.03  # 0.9 m/s, then still from frame 40
    x = np.zeros((T, 22, 3))
    x[:, :, 0] = path[:, None]
    x = x + rng.normal(0.0, 0.002, x.shape)
    contacts = np.zeros((T, 4), bool)
    contacts[42:, 0] = True
    j = CONTACT_INDEX[0]
    late, _ = smooth_joints(x, FPS, SmoothConfig(planted_margin=0), contacts)
    wide, _ = smooth_joints(x, FPS, SmoothConfig(), contacts)
    edge = lambda s: float(np.linalg.norm(np.diff(s[39:44, j], axis=0), axis=-1).sum())  # noqa: E731  (m moved over the landing)
    still = lambda s: float(np.abs(s[44:, j, 0] - 1.2).max())  # noqa: E731
    assert edge(wide) < edge(late)
    assert still(wide) < 0.01
    assert SmoothConfig().planted_margin == 1
