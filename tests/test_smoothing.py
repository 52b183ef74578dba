"""The adaptive smoothing of the fitted joints (smartmocap/fitting/smoothing.py)."""

import math

import numpy as np
import pytest
import torch

from smartmocap.fitting import energies as E
from smartmocap.fitting.config import FitConfig
from smartmocap.fitting.smoothing import (
    SmoothConfig,
    joint_noise_std,
    motion_accel_var,
    smooth_joints,
    smooth_tracks,
)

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


def test_smooth_joints_adapts_to_the_motion():
    """A calm joint is smoothed hard, a fast one kept: both nearer the truth than the noisy input."""
    rng = np.random.default_rng(1)
    t = np.arange(300) / FPS
    calm = np.stack([0.01 * np.sin(2 * math.pi * 0.3 * t), 0 * t, 0.9 + 0 * t], -1)  # a standing person's hip
    fast = np.stack([0.15 * np.sin(2 * math.pi * 3.0 * t), 0.05 * np.cos(2 * math.pi * 3.0 * t), 0.1 + 0 * t], -1)
    truth = np.stack([calm, fast], 1)  # (T, 2, 3)
    noise = rng.normal(0.0, 0.004, truth.shape)
    out, info = smooth_joints(truth + noise, FPS, SmoothConfig())
    err_in = [_rms(noise[:, j]) for j in range(2)]
    err_out = [_rms(out[:, j] - truth[:, j]) for j in range(2)]
    assert err_out[0] < 0.4 * err_in[0]
    assert err_out[1] < 0.9 * err_in[1]
    assert np.sqrt(2) * _rms(out[:, 1, 0]) == pytest.approx(0.15, rel=0.05)  # the fast swing kept
    jerk = lambda x: _rms(np.diff(x, 3, axis=0))  # noqa: E731
    assert jerk(out[:, 0]) < 0.1 * jerk(noise[:, 0])
    assert info["noise_mm"] == pytest.approx(4.0, rel=0.4) and info["moved_mm"] > 0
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
