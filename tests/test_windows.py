"""Training windows: canonical features, split by clip, feature statistics."""

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from smartmocap.body.model import load_body_model
from smartmocap.body.motion import features_to_positions, features_to_rotations
from smartmocap.data.amass import AmassClip, write_clip
from smartmocap.data.windows import MotionWindowDataset, feature_stats, split_clips
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot
from smartmocap.geometry.canonical import canonicalize_motion


@pytest.fixture(scope="module")
def body_model():
    return load_body_model("standin")


def _clip(path, n, seed):
    """A random smooth clip: upright, facing a random yaw, walking somewhere, Z-up world."""
    g = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    aa = 0.3 * np.sin(2 * np.pi * g.uniform(0.3, 1, (22, 3)) * t[:, None, None] + g.uniform(0, 6, (22, 3)))
    yaw = g.uniform(-math.pi, math.pi) + 0.5 * t
    R0 = rot.rotation_about_z(torch.as_tensor(yaw)) @ rot.axis_angle_to_matrix(torch.tensor([math.pi / 2, 0, 0],
                                                                                            dtype=torch.float64))
    aa[:, 0] = rot.matrix_to_axis_angle(R0).numpy()
    poses = np.zeros((n, 72))
    poses[:, :66] = aa.reshape(n, 66)
    trans = np.stack([g.uniform(-5, 5) + 0.7 * t, g.uniform(-5, 5) + 0.2 * t, np.full(n, 0.9)], -1)
    write_clip(path, AmassClip(poses, trans, g.normal(size=10), "neutral", 30.0))
    return path


@pytest.fixture()
def clips(tmp_path):
    return [_clip(tmp_path / f"c{i}.npz", n, i) for i, n in enumerate([40, 60, 33])]


def test_windows_are_canonical(clips, body_model):
    ds = MotionWindowDataset(clips, body_model, window=25, windows_per_clip=3,
                             generator=torch.Generator().manual_seed(1))
    assert len(ds) == 9
    for i in range(len(ds)):
        item = ds[i]
        x = item["x"]
        assert x.shape == (25, 22, 9) and x.dtype == torch.float32
        assert item["body_pose"].shape == (25, 21, 3)
        pos = features_to_positions(x)
        assert torch.allclose(pos[0, 0, :2], torch.zeros(2), atol=1e-5)  # first root on the origin
        fwd = features_to_rotations(x)[0, 0][:, 2]  # body +Z = forward
        fwd_xy = fwd[:2] / fwd[:2].norm()
        assert torch.allclose(fwd_xy, torch.tensor([0.0, 1.0]), atol=1e-5)  # facing +Y
        assert pos[0, 0, 2] > 0.5  # the root keeps its height
        assert item["clip"] == i // 3
        assert torch.isfinite(x).all()


def test_window_contents_match_the_clip(clips, body_model):
    ds = MotionWindowDataset(clips, body_model, window=25)
    clip = np.load(clips[1])
    item = ds.window_at(1, 7)
    np.testing.assert_allclose(item["body_pose"].numpy(), clip["poses"][7:32, 3:66].reshape(25, 21, 3), atol=1e-6)
    # canonicalization is rigid: bone lengths equal those of the mean shape (betas = 0)
    pos = features_to_positions(item["x"])
    rest = body_model.rest_joints(torch.zeros(10))
    l_can = (pos[:, 4] - pos[:, 1]).norm(dim=-1)
    assert torch.allclose(l_can, (rest[4] - rest[1]).norm().expand(25), atol=1e-5)


def test_set_epoch_is_deterministic(clips, body_model):
    a = MotionWindowDataset(clips, body_model, windows_per_clip=4, generator=torch.Generator().manual_seed(3))
    b = MotionWindowDataset(clips, body_model, windows_per_clip=4, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a._starts, b._starts)
    s0 = a._starts.clone()
    a.set_epoch(1)
    assert not torch.equal(a._starts, s0)
    a.set_epoch(0)
    assert torch.equal(a._starts, s0)
    assert int(a._starts[2].max()) <= 33 - 25  # within the shortest clip


def test_short_clips(tmp_path, clips, body_model, capsys):
    short = _clip(tmp_path / "short.npz", 20, 9)
    ds = MotionWindowDataset(clips + [short], body_model)
    assert short not in ds.paths and len(ds.paths) == 3
    assert "short.npz" in capsys.readouterr().err
    with pytest.raises(InputError, match="fewer than one window"):
        MotionWindowDataset([short], body_model)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"junk")
    with pytest.raises(InputError, match="cannot read"):
        MotionWindowDataset([bad], body_model)


def test_feature_stats_over_all_windows(clips, body_model):
    ds = MotionWindowDataset(clips, body_model, window=25)
    mean, std = feature_stats(ds)
    assert mean.shape == (198,) and std.shape == (198,) and np.all(std > 0)
    brute = torch.cat([ds.window_at(c, s)["x"].reshape(25, 198)
                       for c, J in enumerate(ds.joints_w) for s in range(J.shape[0] - 24)])
    np.testing.assert_allclose(mean, brute.double().mean(0).numpy(), atol=1e-5)
    np.testing.assert_allclose(std, brute.double().std(0, unbiased=False).clamp_min(1e-4).numpy(), atol=1e-4)


def test_split_by_clip():
    paths = [f"/d/clip{i:02d}.npz" for i in range(10)]
    train, val = split_clips(paths, val_fraction=0.2, seed=5)
    assert len(val) == 2 and len(train) == 8
    assert not set(train) & set(val) and set(train) | set(val) == {__import__("pathlib").Path(p) for p in paths}
    assert split_clips(list(reversed(paths)), 0.2, 5) == (train, val)  # order-independent, seeded
    assert split_clips(paths, 0.2, 6) != (train, val)
    assert split_clips(paths[:2], 0.2, 0)[1].__len__() == 1


def test_speed_augmentation_plays_clips_faster_or_slower(clips, body_model):
    plain = MotionWindowDataset(clips[1:2], body_model, window=25)
    # speed 1 at an integer start equals the plain window (up to the quaternion round trip)
    same = plain.window_at_speed(0, 10.0, 1.0)
    ref = plain.window_at(0, 10)
    assert torch.allclose(same["x"], ref["x"], atol=1e-5)
    assert torch.allclose(same["body_pose"], ref["body_pose"], atol=1e-5)
    # speed 2: frame k of the window is clip frame start + 2k, canonicalized at the start
    fast = plain.window_at_speed(0, 4.0, 2.0)
    every_other, _, _ = canonicalize_motion(plain.joints_w[0][4:53:2], plain.R_global_w[0][4:53:2])
    assert torch.allclose(features_to_positions(fast["x"]), every_other, atol=1e-5)
    # random speeds stay in range, windows fit their clip (40-frame clip caps the speed at 39/24)
    ds = MotionWindowDataset(clips, body_model, window=25, windows_per_clip=16, speed_range=(0.7, 1.4),
                             generator=torch.Generator().manual_seed(3))
    lengths = torch.tensor([j.shape[0] for j in ds.joints_w], dtype=torch.float64)[:, None]
    assert (ds._speeds >= 0.7 - 1e-9).all() and (ds._speeds <= 1.4 + 1e-9).all()
    assert (ds._starts >= 0).all() and (ds._starts + 24 * ds._speeds <= lengths - 1 + 1e-9).all()
    assert ds._speeds.std() > 0.1  # really random
    for i in range(len(ds)):
        x = ds[i]["x"]
        pos = features_to_positions(x)
        assert torch.isfinite(x).all() and torch.allclose(pos[0, 0, :2], torch.zeros(2), atol=1e-5)
    with pytest.raises(ValueError, match="speed_range"):
        MotionWindowDataset(clips, body_model, speed_range=(1.2, 0.8))


def test_windows_put_the_mean_shape_sole_on_the_floor(tmp_path, body_model):
    """A clip floored with its own (taller) shape: the mean-shape windows are floored again."""
    from smartmocap.data.amass import FloorConfig, put_floor_at_zero, read_amass, sole_offset
    from smartmocap.data.windows import mean_shape_floor

    n = 30
    poses = np.zeros((n, 72))
    poses[:, 0] = math.pi / 2  # standing upright in the Z-up world
    betas = np.zeros(10)
    betas[0] = 2.0  # the first shape component changes the body's size
    clip = AmassClip(poses, np.tile([0.3, -0.2, 1.5], (n, 1)), betas, "neutral", 30.0)
    clip, _ = put_floor_at_zero(clip, body_model, FloorConfig())
    write_clip(tmp_path / "tall.npz", clip)
    clip = read_amass(tmp_path / "tall.npz")

    def lowest_mean_shape_vertex(z_shift):
        from smartmocap.data.amass import clip_tensors

        go, bp, tr = (a[:1] for a in clip_tensors(clip, torch.float32))
        out = body_model(torch.zeros(10), go, bp, tr, return_vertices=True)
        return float(out.vertices[..., 2].min()) - z_shift

    raw = MotionWindowDataset([tmp_path / "tall.npz"], body_model, refloor=False)
    fixed = MotionWindowDataset([tmp_path / "tall.npz"], body_model)
    shift = float(raw.joints_w[0][0, 0, 2] - fixed.joints_w[0][0, 0, 2])
    assert abs(lowest_mean_shape_vertex(0.0)) > 0.01  # the bias: the own-shape floor misplaces the mean shape
    assert abs(lowest_mean_shape_vertex(shift)) < 0.003  # after the fix the mean-shape sole is on z = 0
    assert abs(mean_shape_floor(fixed.joints_w[0], 30.0, sole_offset(body_model))) < 1e-6


def test_assign_splits_pool_and_test_patterns():
    from smartmocap.data.windows import assign_splits

    d1 = [Path(f"/d1/dataset-1_walk_{i:03d}.npz") for i in range(20)]
    d2 = [Path(f"/d2/dataset-2_run_normal_{i:03d}.npz") for i in range(1, 9)]
    s = assign_splits(d1 + d2, 0.2, 0, val_pool=["dataset-1_*"], test=["dataset-2_*_00[123]"])
    assert [p.stem[-3:] for p in s["test"]] == ["001", "002", "003"]
    assert len(s["val"]) == 4 and all(p.parent.name == "d1" for p in s["val"])
    assert set(s["train"]) == set(d1 + d2) - set(s["val"]) - set(s["test"])
    # the pool's validation split is the one split_clips gives on the pool alone (dataset-1's split
    # survives adding dataset-2)
    assert s["val"] == split_clips(d1, 0.2, 0)[1]
    assert assign_splits(d1, 0.2, 0) == {"train": split_clips(d1, 0.2, 0)[0], "val": split_clips(d1, 0.2, 0)[1],
                                        "test": []}


def test_a_repeated_clip_is_loaded_once_and_drawn_twice(clips, body_model):
    ds = MotionWindowDataset([clips[0], clips[1], clips[0]], body_model, windows_per_clip=2)
    assert len(ds) == 6 and ds.paths == [clips[0], clips[1], clips[0]]
    assert ds.joints_w[2] is ds.joints_w[0] and ds.R_global_w[2] is ds.R_global_w[0]
    assert not torch.equal(ds._starts[0], ds._starts[2])  # each copy draws its own windows
