"""Retargeting BVH onto the body model, and the import-bvh command."""

import csv

import numpy as np
import pytest
import torch
import yaml

from smartmocap.body.model import load_body_model
from smartmocap.body.skeleton import JOINT_NAMES, PARENTS
from smartmocap.cli.main import main
from smartmocap.data.amass import read_amass
from smartmocap.data.bvh import Bvh, motion_from_rotations, read_bvh, write_bvh
from smartmocap.data.retarget import axes_to_zup, load_mapping, retarget
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot

J22 = 22


@pytest.fixture(scope="module")
def body_model():
    return load_body_model("standin")


def _dfs_order():
    ch = {j: [k for k in range(J22) if PARENTS[k] == j] for j in range(J22)}
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(ch[j]))
    return order


def _motion(n, fps, seed=0):
    """Smooth known SMPL local rotations (N, 22, 3, 3) and a translation (N, 3), body frame (Y up)."""
    g = np.random.default_rng(seed)
    t = np.arange(n) / fps
    amp = g.uniform(0.1, 0.5, size=(J22, 3))
    freq = g.uniform(0.3, 1.2, size=(J22, 3))
    ph = g.uniform(0, 2 * np.pi, size=(J22, 3))
    aa = amp * np.sin(2 * np.pi * freq * t[:, None, None] + ph)
    aa[:, 0] = 0.0
    aa[:, 0, 1] = 0.8 * t + 0.4  # root: turning about the vertical (Y in the body/BVH frame)
    aa[:, 0, 0] = 0.15 * np.sin(2 * np.pi * 0.5 * t)
    R = rot.axis_angle_to_matrix(torch.as_tensor(aa))
    transl = np.stack([0.5 * t, 0.03 * np.sin(4 * t), 0.2 * t], -1)
    return R, torch.as_tensor(transl)


def _smpl_bvh(body_model, R_local, transl, fps, order="ZXY", six_channel_knees=True):
    """A BVH of SMPL's own skeleton (Y up, cm) and the true joints (N, 22, 3) in the body frame."""
    betas = torch.zeros(10, dtype=torch.float64)
    bm = body_model.double()
    out = bm(betas, R_local[:, 0], R_local[:, 1:J22], transl, return_vertices=False)
    joints_b = out.joints[:, :J22]
    rest = bm.rest_joints(betas)[:J22]
    perm = _dfs_order()
    inv = {j: i for i, j in enumerate(perm)}
    names = [JOINT_NAMES[j] for j in perm]
    parents = [-1 if PARENTS[j] < 0 else inv[PARENTS[j]] for j in perm]
    offsets = np.stack([(rest[j] - rest[PARENTS[j]]).numpy() * 100 if PARENTS[j] >= 0 else np.zeros(3) for j in perm])
    rots = [a + "rotation" for a in order]
    channels = []
    for j in perm:
        if PARENTS[j] < 0 or (six_channel_knees and "knee" in JOINT_NAMES[j]):
            channels.append(["Xposition", "Yposition", "Zposition"] + rots)
        else:
            channels.append(list(rots))
    motion = motion_from_rotations(R_local[:, perm], joints_b[:, 0].numpy() * 100, channels, offsets)
    ends = {inv[j]: np.array([0.0, 5.0, 0.0]) for j in range(J22) if j not in PARENTS[:J22]}
    return Bvh(names, parents, offsets, channels, 1.0 / fps, motion, ends), joints_b


def _identity_mapping(path):
    path.write_text(yaml.safe_dump({"name": "smpl", "up_axis": "Y", "units_to_m": 0.01,
                                    "joints": {n: n for n in JOINT_NAMES[:J22]}}))
    return path


def _clip_joints(body_model, npz):
    clip = read_amass(npz)
    aa = torch.as_tensor(clip.poses[:, :66].reshape(-1, 22, 3))
    R = rot.axis_angle_to_matrix(aa)
    bm = body_model.double()
    return bm(torch.as_tensor(clip.betas), R[:, 0], R[:, 1:], torch.as_tensor(clip.trans),
              return_vertices=False).joints[:, :J22].numpy(), clip


@pytest.mark.parametrize("fps,order", [(30.0, "ZXY"), (60.0, "XYZ")])
def test_bvh_round_trip_within_1cm(tmp_path, body_model, fps, order):
    n = 41 if fps == 30 else 81
    R, tr = _motion(n, fps)
    bvh, joints_b = _smpl_bvh(body_model, R, tr, fps, order)
    write_bvh(tmp_path / "clip.bvh", bvh)
    mapping = _identity_mapping(tmp_path / "smpl.yaml")
    out = tmp_path / "out"
    assert main(["import-bvh", str(tmp_path / "clip.bvh"), "--mapping", str(mapping), "--out", str(out),
                 "--threads", "1"]) == 0
    joints, clip = _clip_joints(body_model, out / "clip.npz")
    truth_w = (axes_to_zup("Y") @ joints_b[..., None])[..., 0].numpy()
    step = int(round(fps / 30))
    truth_w = truth_w[::step]
    assert joints.shape == truth_w.shape  # 30 fps output, duration kept
    assert clip.fps == 30.0
    diff = joints - truth_w
    dz = np.median(diff[..., 2])  # the importer puts the floor at z = 0: one constant shift
    diff[..., 2] -= dz
    assert np.abs(diff).max() < 0.01
    assert clip.extra["retarget_residual_cm"].shape == (joints.shape[0],)
    assert clip.extra["retarget_residual_cm"].mean() < 0.5
    assert np.abs(clip.betas).max() < 0.3  # the stand-in's own proportions: betas stay near 0
    assert str(clip.extra["body_model"]) == "standin"
    # floor: the lowest toes rest just above z = 0 (toe joint above the sole)
    toes = joints[:, [10, 11], 2]
    assert 0.0 < toes.min() < 0.06
    # outputs beside the clip
    rows = list(csv.DictReader(open(out / "import_report.csv")))
    assert rows[0]["clip"] == "clip.bvh" and rows[0]["status"] == "ok"
    assert float(rows[0]["residual_cm_mean"]) == pytest.approx(clip.extra["retarget_residual_cm"].mean(), abs=1e-2)
    assert yaml.safe_load((out / "config.yaml").read_text())["mapping"]["up_axis"] == "Y"
    # poses layout: hands zero
    assert clip.poses.shape == (joints.shape[0], 72) and np.all(clip.poses[:, 66:] == 0)


def test_missing_joint_in_mapping_is_one_clear_error(tmp_path, body_model, capsys):
    R, tr = _motion(30, 30.0)
    bvh, _ = _smpl_bvh(body_model, R, tr, 30.0)
    write_bvh(tmp_path / "c.bvh", bvh)
    m = tmp_path / "m.yaml"
    m.write_text(yaml.safe_dump({"joints": {"pelvis": "pelvis", "head": "Skull"}}))
    with pytest.raises(InputError, match="Skull"):
        retarget(read_bvh(tmp_path / "c.bvh"), load_mapping(m), body_model)
    assert main(["import-bvh", str(tmp_path / "c.bvh"), "--mapping", str(m), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "Skull" in err and "lacks" in err
    assert not (tmp_path / "o" / "c.npz").exists()


def test_batch_mode_skips_bad_and_short_clips(tmp_path, body_model, capsys):
    src = tmp_path / "bvh"
    src.mkdir()
    R, tr = _motion(30, 30.0)
    bvh, _ = _smpl_bvh(body_model, R, tr, 30.0)
    write_bvh(src / "good.bvh", bvh)
    short = Bvh(bvh.names, bvh.parents, bvh.offsets, bvh.channels, bvh.frame_time, bvh.motion[:10], bvh.end_sites)
    write_bvh(src / "short.bvh", short)
    (src / "broken.bvh").write_text("HIERARCHY\nROOT x\n{\n")
    out = tmp_path / "out"
    args = ["import-bvh", str(src), "--mapping", str(_identity_mapping(tmp_path / "m.yaml")), "--out", str(out),
            "--pose-iters", "50"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "short.bvh" in err and "broken.bvh" in err
    assert sorted(p.name for p in out.glob("*.npz")) == ["good.npz"]
    status = {r["clip"]: r["status"] for r in csv.DictReader(open(out / "import_report.csv"))}
    assert status["good.bvh"] == "ok" and status["short.bvh"].startswith("skipped")
    # never overwrite without --overwrite
    assert main(args) == 2
    assert "--overwrite" in capsys.readouterr().err
    # a single short file is an error
    assert main(["import-bvh", str(src / "short.bvh"), "--mapping", str(tmp_path / "m.yaml"),
                 "--out", str(tmp_path / "o2")]) == 2
    assert "fewer than" in capsys.readouterr().err


def test_presets_load_and_bad_mapping(tmp_path):
    bandai = load_mapping("bandai")
    assert bandai.up_axis == "Y" and bandai.units_to_m == 0.01
    assert {"Hips", "UpperLeg_L", "Toes_R", "Hand_L", "Head"} <= bandai.bvh_joints()
    cmu = load_mapping("cmu")
    assert {"Hips", "LeftUpLeg", "RightToeBase", "LeftHand"} <= cmu.bvh_joints()
    for m in (bandai, cmu):
        assert {JOINT_NAMES[t.smpl] for t in m.targets} | set(m.unmapped) == set(JOINT_NAMES[:J22])
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"joints": {"pelvis": "Hips", "tail": "Tail"}}))
    with pytest.raises(InputError, match="unknown SMPL body joint 'tail'"):
        load_mapping(bad)
    with pytest.raises(InputError, match="not found"):
        load_mapping(tmp_path / "none.yaml")
