"""Left/right swaps found against the body and undone (smartmocap/fitting/swaps.py)."""

import numpy as np
import pytest
import torch

from smartmocap.fitting.config import FitConfig
from smartmocap.fitting.data import FitData
from smartmocap.fitting.swaps import SwapConfig, find_swaps, unswap
from smartmocap.io.formats import get_format, side_permutation
from smartmocap.synth.noise import swap_runs, swap_sides


def _scene(C=3, T=80, seed=0):
    """A body's reprojection (keypoints spread left/right of the midline), detections of it with
    3 px noise, and the same detections with runs of frames swapped per camera."""
    fmt = get_format("BODY_25")
    K = fmt.num_keypoints
    rng = np.random.default_rng(seed)
    x = np.array([-60.0 if n.startswith("left_") else 60.0 if n.startswith("right_") else 0.0 for n in fmt.names])
    y = np.linspace(0.0, 400.0, K)
    pred = np.zeros((C, T, K, 2))
    pred[..., 0] = 500.0 + x + 20.0 * np.sin(np.arange(T) / 10.0)[None, :, None]
    pred[..., 1] = 100.0 + y
    obs = pred + rng.normal(0.0, 3.0, pred.shape)
    conf = np.full((C, T, K), 0.9)
    swapped = swap_runs(C, T, 0.03, rng)
    obs_sw = swap_sides(np.concatenate([obs, conf[..., None]], -1), swapped, fmt.names)
    t = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    return fmt, t(pred), t(obs_sw[..., :2]), t(obs_sw[..., 2]), torch.as_tensor(swapped), t(obs)


def test_side_permutation():
    fmt = get_format("BODY_25")
    perm = torch.tensor(side_permutation(fmt.names))
    assert perm[fmt.index("left_knee")] == fmt.index("right_knee") and perm[fmt.index("right_eye")] == fmt.index("left_eye")
    assert perm[fmt.index("nose")] == fmt.index("nose")
    assert torch.equal(perm[perm], torch.arange(len(fmt.names)))  # an involution
    assert side_permutation(("a", "left_x")) == [0, 1]  # no counterpart: itself


def test_find_swaps_finds_the_swapped_frames_and_unswap_undoes_them():
    fmt, pred, obs, conf, truth, clean = _scene()
    perm = torch.tensor(side_permutation(fmt.names))
    found, kept = find_swaps(pred, obs, conf, perm, SwapConfig())
    assert truth.any() and kept.all()
    assert torch.equal(found, truth)
    C, T, K = obs.shape[:3]
    fd = FitData(kp2d=obs, conf=conf, K=torch.eye(3, dtype=torch.float64).expand(C, 3, 3).clone(),
                 dist=torch.zeros(C, 5, dtype=torch.float64), image_size=torch.tensor([[1000, 1000]] * C),
                 moving=torch.zeros(C, dtype=torch.bool), frame_ids=torch.arange(T), fps=30.0,
                 camera_names=[f"c{i}" for i in range(C)], keypoint_format="BODY_25")
    fixed = unswap(fd, found, perm)
    assert torch.allclose(fixed.kp2d, clean)  # every swapped frame back as detected
    assert torch.equal(fd.kp2d, obs)  # the input is not changed


def test_find_swaps_leaves_clean_detections_and_a_mirrored_camera_alone():
    fmt, pred, obs, conf, truth, clean = _scene(seed=1)
    perm = torch.tensor(side_permutation(fmt.names))
    found, kept = find_swaps(pred, clean, conf, perm, SwapConfig())
    assert not found.any() and kept.all()  # noise alone is never a swap
    # a camera whose every frame looks swapped: the body is more likely mirrored there; left alone
    mirrored = clean.clone()
    mirrored[0] = clean[0][..., perm, :]
    found, kept = find_swaps(pred, mirrored, conf, perm, SwapConfig())
    assert not bool(kept[0]) and not found[0].any() and kept[1:].all()


def test_swap_config_is_validated():
    with pytest.raises(ValueError, match="swaps.ratio"):
        SwapConfig(ratio=1.5).validate()
    cfg = FitConfig()
    cfg.swaps = SwapConfig(max_share=0.0)
    with pytest.raises(Exception, match="swaps.max_share"):
        cfg.validate()
