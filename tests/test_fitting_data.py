"""FitData: the fitter's tensors from a synthetic phones scene (subset, slices, chunks, undistortion)."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from smartmocap.errors import InputError
from smartmocap.fitting.data import FitData
from smartmocap.geometry.cameras import project
from smartmocap.io.sequence import load_sequence
from smartmocap.synth.scene import SynthConfig, make_scene


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("phones")
    make_scene(SynthConfig(out=str(out), rig="phones", frames=30))
    return load_sequence(out), np.load(out / "gt.npz")


def test_from_sequence_shapes_and_values(scene):
    seq, gt = scene
    d = FitData.from_sequence(seq)
    C, T, K = seq.kp2d_obs.shape[:3]
    assert (C, T) == (4, 30) and d.num_cameras == C and d.num_frames == T and d.batch_shape == ()
    assert d.kp2d.shape == (C, T, K, 2) and d.conf.shape == (C, T, K) and d.kp2d.dtype == torch.float32
    assert d.K.shape == (C, 3, 3) and d.dist.shape == (C, 5) and d.image_size.shape == (C, 2)
    assert d.moving.dtype == torch.bool and d.moving.tolist() == gt["moving"].tolist() == [False, True, False, True]
    assert d.frame_ids.dtype == torch.int64 and d.frame_ids.tolist() == list(range(30))
    assert d.fps == 30.0 and d.camera_names == seq.camera_names and d.keypoint_format == "BODY_25"
    obs = gt["kp2d_obs"]
    assert torch.equal(d.conf == 0, torch.from_numpy(obs[..., 2] == 0))
    assert 0 < int((d.conf == 0).sum()) < d.conf.numel()  # some keypoints are missing, most are not
    seen = obs[..., 2] > 0
    assert np.allclose(d.kp2d.numpy()[seen], obs[..., :2][seen], atol=1e-3)
    assert (d.kp2d[d.conf == 0] == 0).all()
    assert np.allclose(d.K.numpy(), gt["K"], rtol=1e-6) and np.array_equal(d.image_size.numpy(), gt["image_size"])
    assert (d.dist == 0).all()
    # the truth projects onto the observations (within detector noise) with these intrinsics
    uv, _ = project(torch.as_tensor(gt["keypoints3d"])[None].float(), torch.as_tensor(gt["R_w2c"]).float(),
                    torch.as_tensor(gt["t_w2c"]).float(), d.K[:, None], d.dist[:, None])
    good = torch.from_numpy(seen & ~gt["outlier"]) & torch.isfinite(uv).all(-1)
    sigma = torch.from_numpy(gt["sigma_px"])[good]  # the scene's per-axis noise std
    ratio = (uv - d.kp2d)[good].norm(dim=-1) / sigma  # a 2D gaussian's norm: median 1.18 sigma
    assert 1.0 < ratio.median() < 1.4, ratio.median()
    d64 = FitData.from_sequence(seq, dtype=torch.float64)
    assert d64.kp2d.dtype == d64.conf.dtype == d64.K.dtype == d64.dist.dtype == torch.float64


def test_camera_subset_order_and_errors(scene):
    seq, _ = scene
    names = seq.camera_names
    d = FitData.from_sequence(seq, cameras=[names[3], names[0]])
    full = FitData.from_sequence(seq)
    assert d.camera_names == [names[3], names[0]] and d.num_cameras == 2
    assert torch.equal(d.kp2d, full.kp2d[[3, 0]]) and torch.equal(d.K, full.K[[3, 0]])
    assert d.moving.tolist() == [True, False]
    assert torch.equal(full.select_cameras([names[3], names[0]]).kp2d, d.kp2d)
    with pytest.raises(InputError, match=r"unknown camera\(s\) 'nope'.*known: " + names[0]) as e:
        FitData.from_sequence(seq, cameras=[names[0], "nope"])
    assert e.value.path == seq.root / "cameras.yaml"
    with pytest.raises(InputError, match="more than once"):
        FitData.from_sequence(seq, cameras=[names[1], names[1]])
    with pytest.raises(InputError, match="no camera"):
        FitData.from_sequence(seq, cameras=[])
    with pytest.raises(InputError, match="unknown"):
        full.select_cameras(["nope"])


def test_frame_slice(scene):
    seq, _ = scene
    full = FitData.from_sequence(seq)
    d = FitData.from_sequence(seq, frames=slice(5, 25))
    assert d.num_frames == 20 and d.frame_ids.tolist() == list(range(5, 25)) and d.fps == 30.0
    assert torch.equal(d.kp2d, full.kp2d[:, 5:25]) and torch.equal(d.conf, full.conf[:, 5:25])
    s = FitData.from_sequence(seq, frames=slice(0, None, 2))
    assert s.num_frames == 15 and s.fps == 15.0 and torch.equal(s.conf, full.conf[:, ::2])
    with pytest.raises(InputError, match="select none"):
        FitData.from_sequence(seq, frames=slice(40, 50))
    with pytest.raises(InputError, match="positive step"):
        FitData.from_sequence(seq, frames=slice(None, None, -1))


def test_chunks(scene):
    seq, _ = scene
    d = FitData.from_sequence(seq)
    starts = torch.tensor([0, 3, 5])
    c = d.chunk(starts, 25)
    C, K = d.num_cameras, d.kp2d.shape[-2]
    assert c.kp2d.shape == (3, C, 25, K, 2) and c.conf.shape == (3, C, 25, K) and c.frame_ids.shape == (3, 25)
    assert c.batch_shape == (3,) and c.num_frames == 25 and c.num_cameras == C
    for n, s in enumerate(starts.tolist()):
        assert torch.equal(c.kp2d[n], d.kp2d[:, s:s + 25]) and torch.equal(c.conf[n], d.conf[:, s:s + 25])
        assert c.frame_ids[n].tolist() == list(range(s, s + 25))
    assert c.K is d.K and c.moving is d.moving and c.camera_names == d.camera_names
    assert torch.equal(d.chunk([5], 25).kp2d[0], c.kp2d[2])  # a list of ints works too
    assert torch.equal(c.visible_cameras(), d.visible_cameras())
    assert c.undistorted_kp2d().shape == c.kp2d.shape
    assert torch.equal(c.select_cameras([d.camera_names[2]]).kp2d, c.kp2d[:, 2:3])
    with pytest.raises(ValueError, match="leave the 30 frames"):
        d.chunk([0, 6], 25)
    with pytest.raises(ValueError, match="leave"):
        d.chunk([-1], 5)
    with pytest.raises(ValueError, match="unbatched"):
        c.chunk([0], 5)


def test_visible_cameras(scene):
    seq, _ = scene
    d = FitData.from_sequence(seq)
    assert d.visible_cameras().tolist() == [True] * 4
    conf = d.conf.clone()
    conf[1] = 0
    blind = replace(d, conf=conf)
    assert blind.visible_cameras().tolist() == [True, False, True, True]
    conf2 = torch.zeros_like(conf)
    conf2[2, 17, 4] = 0.3  # one keypoint in one frame is enough
    assert replace(d, conf=conf2).visible_cameras().tolist() == [False, False, True, False]
    assert replace(d, conf=conf2).chunk([10, 15], 5).visible_cameras().tolist() == [False, False, True, False]
    assert replace(d, conf=conf2).chunk([0, 20], 5).visible_cameras().tolist() == [False] * 4


def test_undistorted_kp2d(scene):
    seq, _ = scene
    d = FitData.from_sequence(seq, dtype=torch.float64)
    assert torch.equal(d.undistorted_kp2d(), d.kp2d)  # no distortion: unchanged, bit for bit
    dist = torch.zeros_like(d.dist)
    dist[1] = torch.tensor([-0.25, 0.08, 0.001, -0.0005, -0.01], dtype=torch.float64)
    dd = replace(d, dist=dist)
    und = dd.undistorted_kp2d()
    assert torch.equal(und[[0, 2, 3]], d.kp2d[[0, 2, 3]]) and torch.equal(und[d.conf == 0], d.kp2d[d.conf == 0])
    seen = dd.conf[1] > 0
    moved = (und[1] - d.kp2d[1])[seen].norm(dim=-1)
    assert moved.max() > 1.0  # the lens model really moved the points
    # distorting the undistorted pixels gives the observations back
    Kinv = torch.linalg.inv(dd.K[1])
    xy = und[1] @ Kinv[:2, :2].T + Kinv[:2, 2]
    p_c = torch.cat([xy, torch.ones_like(xy[..., :1])], -1)  # points at depth 1 in camera 1's frame
    eye, zero = torch.eye(3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64)
    redist, _ = project(p_c, eye, zero, dd.K[1], dist[1])
    assert (redist - d.kp2d[1])[seen].norm(dim=-1).max() < 1e-6


def test_to_device_moves_every_tensor(scene):
    seq, _ = scene
    d = FitData.from_sequence(seq).chunk([0, 2], 10)
    m = d.to("cpu")
    assert isinstance(m, FitData) and m.batch_shape == (2,)
    for f in ("kp2d", "conf", "K", "dist", "image_size", "moving", "frame_ids"):
        a, b = getattr(d, f), getattr(m, f)
        assert b.device.type == "cpu" and b.dtype == a.dtype and torch.equal(a, b)
    assert m.fps == d.fps and m.camera_names == d.camera_names and m.keypoint_format == d.keypoint_format
    m2 = d.to(torch.device("meta"))
    assert all(getattr(m2, f).device.type == "meta" for f in ("kp2d", "conf", "K", "dist", "image_size", "moving",
                                                               "frame_ids"))


def test_inconsistent_shapes_are_refused(scene):
    seq, _ = scene
    d = FitData.from_sequence(seq)
    with pytest.raises(ValueError, match="conf"):
        replace(d, conf=d.conf[:, :-1])
    with pytest.raises(ValueError, match="kp2d"):
        replace(d, camera_names=d.camera_names[:2])
    with pytest.raises(ValueError, match="frame_ids"):
        replace(d, frame_ids=d.frame_ids[:-1])
    with pytest.raises(ValueError, match="K must be"):
        replace(d, K=d.K[:2])


def test_chunks_of_unequal_length_are_padded_with_unseen_frames(scene):
    data = FitData.from_sequence(scene[0])
    c = data.chunk([0, 20], 12, lengths=[12, 7])
    assert c.kp2d.shape[:3] == (2, data.num_cameras, 12)
    assert torch.equal(c.kp2d[1, :, :7], data.kp2d[:, 20:27]) and torch.equal(c.conf[1, :, :7], data.conf[:, 20:27])
    assert (c.conf[1, :, 7:] == 0).all() and c.frame_ids[1].tolist() == list(range(20, 27)) + [26] * 5
    with pytest.raises(ValueError, match="lengths"):
        data.chunk([0], 5, lengths=[6])
