"""AMASS reader and HuMoR-style preprocessing, on files the tests write in AMASS layout."""

import csv
import math

import numpy as np
import pytest
import torch

from smartmocap.body.model import load_body_model
from smartmocap.cli.main import main
from smartmocap.data.amass import (AmassConfig, ClipRejected, FloorConfig, estimate_floor, excluded,
                                   preprocess_clip, read_amass, resample_clip, resample_rotations)
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot


@pytest.fixture(scope="module")
def body_model():
    return load_body_model("standin")


def _write_amass(path, n=481, fps=120.0, z0=0.7, smplh=True, walk=True):
    """An AMASS-layout clip: upright body (root = +90 deg about X), walking along +X."""
    t = np.arange(n) / fps
    poses = np.zeros((n, 156 if smplh else 72))
    poses[:, 0] = math.pi / 2  # body Y-up -> world Z-up
    if walk:
        poses[:, 3 + 0] = 0.25 * np.sin(2 * np.pi * t)  # left hip swings about x
        poses[:, 6 + 0] = -0.25 * np.sin(2 * np.pi * t)
    poses[:, 66:] = 0.3  # hand values that the reader must drop
    trans = np.stack([0.3 * t, np.zeros(n), np.full(n, z0)], -1)
    np.savez(path, poses=poses, trans=trans, betas=np.zeros(16), gender=np.array("male"),
             mocap_framerate=np.array(fps), dmpls=np.zeros((n, 8)))
    return path


def test_reader_layout(tmp_path):
    clip = read_amass(_write_amass(tmp_path / "a_poses.npz"))
    assert clip.poses.shape == (481, 72) and np.all(clip.poses[:, 66:] == 0)
    assert clip.betas.shape == (10,) and clip.gender == "male" and clip.fps == 120.0
    clip72 = read_amass(_write_amass(tmp_path / "b.npz", smplh=False))
    assert clip72.poses.shape == (481, 72)


def test_resampling_120_to_30_keeps_duration_and_slerps(tmp_path):
    clip = read_amass(_write_amass(tmp_path / "a.npz", n=481))
    c30 = resample_clip(clip, 30.0)
    assert c30.fps == 30.0
    assert (c30.poses.shape[0] - 1) / 30.0 == pytest.approx((481 - 1) / 120.0)
    # every 4th source frame is an output frame
    np.testing.assert_allclose(c30.trans, clip.trans[::4], atol=1e-9)
    R30 = rot.axis_angle_to_matrix(torch.as_tensor(c30.poses.reshape(-1, 24, 3)))
    R120 = rot.axis_angle_to_matrix(torch.as_tensor(clip.poses.reshape(-1, 24, 3)))[::4]
    assert torch.allclose(R30, R120, atol=1e-6)
    # slerp between frames: a constant-rate turn about z is interpolated at constant rate
    ang = torch.linspace(0, 1.5, 4, dtype=torch.float64)  # 4 frames at 3 fps
    R = rot.rotation_about_z(ang)
    R9 = resample_rotations(R, 3.0, 9.0)
    assert R9.shape[0] == 10
    got = rot.matrix_to_axis_angle(R9)[:, 2]
    assert torch.allclose(got, torch.linspace(0, 1.5, 10, dtype=torch.float64), atol=1e-6)


def test_preprocess_trims_and_puts_floor_at_zero(tmp_path, body_model):
    clip = read_amass(_write_amass(tmp_path / "a.npz", n=481, z0=0.7))
    out = preprocess_clip(clip, body_model, AmassConfig())
    n30 = 121
    assert out.poses.shape[0] == n30 - 2 * int(n30 * 0.1)
    # the mesh of the (flat-footed, upright) body touches z = 0
    aa = torch.as_tensor(out.poses[:, :66].reshape(-1, 22, 3), dtype=torch.float32)
    R = rot.axis_angle_to_matrix(aa)
    v = body_model(torch.zeros(10), R[:, 0], R[:, 1:], torch.as_tensor(out.trans, dtype=torch.float32)).vertices
    assert v[..., 2].min().item() == pytest.approx(0.0, abs=0.01)
    # the same motion at another height gives the same output
    out2 = preprocess_clip(read_amass(_write_amass(tmp_path / "b.npz", n=481, z0=-0.3)), body_model)
    np.testing.assert_allclose(out2.trans, out.trans, atol=1e-4)


def test_short_clip_and_raised_terrain_are_rejected(tmp_path, body_model):
    short = read_amass(_write_amass(tmp_path / "s.npz", n=130))  # ~1.08 s -> 0.87 s after trimming
    with pytest.raises(ClipRejected, match="under 1 s"):
        preprocess_clip(short, body_model)
    # toes resting on two levels 0.3 m apart: raised terrain
    toes = np.zeros((200, 2, 3))
    toes[100:, :, 2] = 0.3
    floor, raised = estimate_floor(toes, 30.0, sole=0.02)
    assert floor == pytest.approx(-0.02) and raised == pytest.approx(0.5, abs=0.01)
    toes[100:, :, 2] = 0.0
    assert estimate_floor(toes, 30.0, 0.02, FloorConfig())[1] == 0.0


@pytest.mark.parametrize("keys,msg", [
    ({"poses": np.zeros((10, 12)), "trans": np.zeros((10, 3)), "mocap_framerate": 30.0}, "'poses' has shape"),
    ({"poses": np.zeros((10, 72)), "trans": np.zeros((9, 3)), "mocap_framerate": 30.0}, "'trans' has shape"),
    ({"poses": np.zeros((10, 72)), "trans": np.zeros((10, 3))}, "mocap_framerate"),
    ({"trans": np.zeros((10, 3)), "mocap_framerate": 30.0}, "missing 'poses'"),
    ({"poses": np.full((10, 72), np.nan), "trans": np.zeros((10, 3)), "mocap_framerate": 30.0}, "NaN"),
])
def test_wrong_layout_is_one_clear_error(tmp_path, keys, msg):
    p = tmp_path / "bad.npz"
    np.savez(p, **keys)
    with pytest.raises(InputError, match=msg):
        read_amass(p)


def test_corrupt_file(tmp_path):
    p = tmp_path / "c.npz"
    p.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="cannot read"):
        read_amass(p)


def test_name_filters():
    pats = AmassConfig().exclude
    assert excluded("BioMotionLab_NTroje/rub001/0005_treadmill_fast_poses.npz", pats)
    assert excluded("BioMotionLab_NTroje/rub012/0027_normal_walk2_poses.npz", pats)
    assert excluded("MPI_HDM05/dg/HDM_dg_07-01_skating_poses.npz", pats)
    assert excluded("CMU/01/01_01_poses.npz", pats) is None
    assert excluded("KIT/3/normal_walk_poses.npz", pats) is None  # the normal_ filter is scoped
    assert excluded("CMU/01/01_01_poses.npz", ["cmu/01"]) == "cmu/01"


def test_import_amass_command(tmp_path, body_model, capsys):
    root = tmp_path / "amass"
    (root / "CMU" / "01").mkdir(parents=True)
    (root / "BioMotionLab_NTroje" / "rub001").mkdir(parents=True)
    _write_amass(root / "CMU" / "01" / "01_01_poses.npz")
    _write_amass(root / "BioMotionLab_NTroje" / "rub001" / "0001_treadmill_norm_poses.npz")
    _write_amass(root / "CMU" / "01" / "01_02_poses.npz", n=100)
    (root / "CMU" / "01" / "broken_poses.npz").write_bytes(b"x")
    out = tmp_path / "out"
    assert main(["import-amass", str(root), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "broken_poses.npz" in err
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*.npz")) == ["CMU/01/01_01_poses.npz"]
    rows = {r["clip"]: r["status"] for r in csv.DictReader(open(out / "import_report.csv"))}
    assert rows["BioMotionLab_NTroje/rub001/0001_treadmill_norm_poses.npz"].startswith("excluded")
    assert rows["CMU/01/01_02_poses.npz"].startswith("rejected")
    clip = read_amass(out / "CMU" / "01" / "01_01_poses.npz")
    assert clip.fps == 30.0 and clip.poses.shape[1] == 72
    assert (out / "config.yaml").exists()
    assert main(["import-amass", str(root), "--out", str(out)]) == 2  # no overwrite
    assert main(["import-amass", str(root / "CMU" / "01" / "01_02_poses.npz"), "--out", str(tmp_path / "o2")]) == 2
    assert "rejected" in capsys.readouterr().err
