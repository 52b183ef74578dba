"""Retargeting BVH onto the body model, and the import-bvh command."""

import csv

import numpy as np
import pytest
import torch
import yaml

from smartmocap.body.model import load_body_model
from smartmocap.body.skeleton import JOINT_NAMES, PARENTS
from smartmocap.cli.main import main
from smartmocap.data.amass import estimate_floor, read_amass, sole_heights, sole_offset
from smartmocap.data.bvh import Bvh, bvh_positions, motion_from_rotations, read_bvh, write_bvh
from smartmocap.data.retarget import (
    RetargetConfig,
    axes_to_zup,
    flat_foot_rotations,
    load_mapping,
    mapping_to_dict,
    planted_frames,
    retarget,
)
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
    # floor: the static-toe rule (estimate_floor) on the output toes puts the resting sole at z = 0
    sole = sole_offset(body_model, torch.as_tensor(clip.betas))
    assert estimate_floor(joints[:, [10, 11]], 30.0, sole, root_z=joints[:, 0, 2])[0] == pytest.approx(0.0, abs=1e-3)
    assert clip.extra["contacts"].shape == (joints.shape[0], 4)
    # outputs beside the clip
    rows = list(csv.DictReader(open(out / "import_report.csv")))
    assert rows[0]["clip"] == "clip.bvh" and rows[0]["status"] == "ok"
    assert float(rows[0]["residual_cm_mean"]) == pytest.approx(clip.extra["retarget_residual_cm"].mean(), abs=1e-2)
    assert yaml.safe_load((out / "config.yaml").read_text())["_mapping"]["up_axis"] == "Y"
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
    # CMU maps the whole spine (spine2 included) and takes the root's correction for end joints
    assert cmu.unmapped == [] and {"LowerBack", "Spine", "Spine1", "Neck1", "Head"} <= cmu.bvh_joints()
    assert (bandai.end_correction, cmu.end_correction) == ("parent", "root")
    bad_end = tmp_path / "bad_end.yaml"
    bad_end.write_text(yaml.safe_dump({"joints": {"pelvis": "Hips"}, "end_correction": "child"}))
    with pytest.raises(InputError, match="end_correction must be"):
        load_mapping(bad_end)
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"joints": {"pelvis": "Hips", "tail": "Tail"}}))
    with pytest.raises(InputError, match="unknown SMPL body joint 'tail'"):
        load_mapping(bad)
    with pytest.raises(InputError, match="not found"):
        load_mapping(tmp_path / "none.yaml")


# ---------------------------------------------------------------------------------------------
# CMU skeleton (cgspeed BVH conversion): the spine must stay anatomical
# ---------------------------------------------------------------------------------------------
# (joint, parent, OFFSET in CMU units as in the cmu-mocap BVH files, SMPL joint driving it, SMPL
# joint at the end of the bone it drives or None). The BVH is posed so that each CMU bone points
# along its SMPL counterpart: its global rotation is the SMPL joint's times a fixed rest alignment.
CMU_SKELETON = [
    ("Hips", None, (0, 0, 0), "pelvis", None),
    ("LHipJoint", "Hips", (0, 0, 0), "pelvis", "left_hip"),
    ("LeftUpLeg", "LHipJoint", (1.36306, -1.79463, 0.83929), "left_hip", "left_knee"),
    ("LeftLeg", "LeftUpLeg", (2.44811, -6.72613, 0), "left_knee", "left_ankle"),
    ("LeftFoot", "LeftLeg", (2.56220, -7.03959, 0), "left_ankle", "left_foot"),
    ("LeftToeBase", "LeftFoot", (0.15764, -0.43311, 2.32255), "left_foot", None),
    ("RHipJoint", "Hips", (0, 0, 0), "pelvis", "right_hip"),
    ("RightUpLeg", "RHipJoint", (-1.30552, -1.79463, 0.83929), "right_hip", "right_knee"),
    ("RightLeg", "RightUpLeg", (-2.54253, -6.98555, 0), "right_knee", "right_ankle"),
    ("RightFoot", "RightLeg", (-2.56826, -7.05623, 0), "right_ankle", "right_foot"),
    ("RightToeBase", "RightFoot", (-0.16473, -0.45259, 2.36315), "right_foot", None),
    ("LowerBack", "Hips", (0, 0, 0), "spine1", "spine2"),
    ("Spine", "LowerBack", (0.02827, 2.03559, -0.19338), "spine2", "spine3"),
    ("Spine1", "Spine", (0.05672, 2.04885, -0.04275), "spine3", None),
    ("Neck", "Spine1", (0, 0, 0), "neck", "head"),
    ("Neck1", "Neck", (-0.05417, 1.74624, 0.17202), "neck", "head"),
    ("Head", "Neck1", (0.10407, 1.76136, -0.12397), "head", None),
    ("LeftShoulder", "Spine1", (0, 0, 0), "left_collar", "left_shoulder"),
    ("LeftArm", "LeftShoulder", (3.36241, 1.20089, -0.31121), "left_shoulder", "left_elbow"),
    ("LeftForeArm", "LeftArm", (4.98300, 0, 0), "left_elbow", "left_wrist"),
    ("LeftHand", "LeftForeArm", (3.48356, 0, 0), "left_wrist", None),
    ("RightShoulder", "Spine1", (0, 0, 0), "right_collar", "right_shoulder"),
    ("RightArm", "RightShoulder", (-3.13660, 1.37405, -0.40465), "right_shoulder", "right_elbow"),
    ("RightForeArm", "RightArm", (-5.24190, 0, 0), "right_elbow", "right_wrist"),
    ("RightHand", "RightForeArm", (-3.44417, 0, 0), "right_wrist", None),
]
CMU_UNIT = 0.056444
SPINE = ("spine1", "spine2", "spine3", "neck")
# the preset before the fix: spine2 unmapped, spine3 / neck on Spine1 / Neck1 directly
OLD_CMU = {"name": "cmu-old", "up_axis": "Y", "units_to_m": CMU_UNIT, "unmapped": ["spine2"], "joints": {
    "pelvis": {"bvh": "Hips", "weight": 0.5, "orient": "Hips"}, "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg",
    "left_knee": "LeftLeg", "right_knee": "RightLeg", "left_ankle": "LeftFoot", "right_ankle": "RightFoot",
    "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
    "spine1": {"bvh": "Spine", "weight": 0.3, "orient": "Spine"},
    "spine3": {"bvh": "Spine1", "weight": 0.3, "orient": "Spine1"},
    "neck": {"bvh": "Neck1", "weight": 0.3, "orient": "Neck1"},
    "head": {"bvh": "Head", "weight": 0.3, "orient": "Head"},
    "left_collar": {"bvh": "LeftShoulder", "weight": 0.5, "orient": "LeftShoulder"},
    "right_collar": {"bvh": "RightShoulder", "weight": 0.5, "orient": "RightShoulder"},
    "left_shoulder": "LeftArm", "right_shoulder": "RightArm", "left_elbow": "LeftForeArm",
    "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand"}}


def _min_rotation_np(a, b):
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v = np.cross(a, b)
    s, c = np.linalg.norm(v), float(a @ b)
    if s < 1e-12:
        return np.eye(3)
    return rot.axis_angle_to_matrix(torch.as_tensor(v / s * np.arctan2(s, c))).numpy()


def _cmu_bvh(body_model, go_b, bp, transl_b, fps):
    """A cgspeed-layout CMU BVH following an SMPL motion given in the body frame (Y up):
    ``go_b (N,3,3)``, ``bp (N,21,3,3)``, ``transl_b (N,3)`` metres."""
    from smartmocap.body.skeleton import JOINT_INDEX as JI

    bm = body_model.double()
    betas = torch.zeros(10, dtype=torch.float64)
    out = bm(betas, go_b, bp, transl_b, return_vertices=False)
    G, J = out.R_global.numpy(), out.joints.numpy()
    rest = bm.rest_joints(betas).numpy()
    names = [c[0] for c in CMU_SKELETON]
    parents = [-1 if c[1] is None else names.index(c[1]) for c in CMU_SKELETON]
    offsets = np.array([c[2] for c in CMU_SKELETON], dtype=np.float64)
    Gc = np.zeros((G.shape[0], len(names), 3, 3))
    for j, (_, _, _, drv, end) in enumerate(CMU_SKELETON):
        A = np.eye(3)
        if end is not None:  # the CMU rest bone onto the SMPL rest bone
            child = parents.index(j)
            A = _min_rotation_np(offsets[child], rest[JI[end]] - rest[JI[drv]])
        Gc[:, j] = G[:, JI[drv]] @ A
    L = np.stack([Gc[:, j] if p < 0 else np.swapaxes(Gc[:, p], -1, -2) @ Gc[:, j] for j, p in enumerate(parents)], 1)
    root = J[:, 0] + G[:, 0] @ np.array([0.0, 0.024, 0.0])  # CMU's Hips sits a little above SMPL's pelvis
    channels = [["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]] + \
        [["Zrotation", "Yrotation", "Xrotation"]] * (len(names) - 1)
    motion = motion_from_rotations(L, root / CMU_UNIT, channels, offsets)
    ends = {names.index("Head"): np.array([0.0372, 1.77044, -0.06241]),
            names.index("LeftToeBase"): np.array([0.0, 0.0, 1.18966]),
            names.index("RightToeBase"): np.array([0.0, 0.0, 1.21082]),
            names.index("LeftHand"): np.array([0.71526, 0, 0]), names.index("RightHand"): np.array([-0.62253, 0, 0])}
    return Bvh(names, parents, offsets, channels, 1.0 / fps, motion, ends)


def _euler(n, angles):
    """{joint index 1..21: (N, 3) XYZ radians} -> (N, 21, 3, 3) local rotations."""
    e = np.zeros((n, 21, 3))
    for j, a in angles.items():
        e[:, j - 1] = a
    return rot.euler_to_matrix(torch.as_tensor(e), "XYZ")


def _walk_source(body_model, n=360, fps=120.0):
    """The built-in walk in the body frame, with a swaying spine and a nodding head."""
    from smartmocap.synth.motion import BODY_TO_WORLD, builtin_motion

    m = builtin_motion(n, fps)
    B = torch.as_tensor(BODY_TO_WORLD)
    go = B.T @ rot.axis_angle_to_matrix(torch.as_tensor(m.global_orient))
    bp = rot.axis_angle_to_matrix(torch.as_tensor(m.body_pose.reshape(n, 21, 3)))
    ph = 2 * np.pi * 0.9 * np.arange(n) / fps
    sway = _euler(n, {3: np.stack([0.05 + 0.03 * np.sin(ph), 0 * ph, 0.05 * np.sin(ph)], -1),
                      6: np.stack([0.03 * np.sin(ph), 0 * ph, 0.04 * np.sin(ph)], -1),
                      9: np.stack([0.02 * np.sin(ph), 0.05 * np.sin(ph), 0.03 * np.sin(ph)], -1),
                      12: np.stack([0.08 * np.sin(2 * ph), 0 * ph, 0 * ph], -1)})
    bp = bp @ sway
    tr = (B.T @ torch.as_tensor(m.transl)[..., None])[..., 0]
    return go, bp, tr


def _jump_source(body_model, n=240, fps=120.0):
    """A standing jump in the body frame: crouch with the trunk leaning forward and the arms
    swinging back, take-off, 0.4 s of flight, landing in a crouch, standing up."""
    t = np.arange(n) / fps
    bend = np.interp(t, [0, 0.3, 0.55, 0.65, 1.05, 1.25, 1.6, 2.0], [0, 1, 1, 0, 0.2, 0.9, 0.2, 0])
    z = np.zeros(n)
    arms = np.interp(t, [0, 0.5, 0.65, 1.0, 1.6, 2.0], [0, -0.8, 0.9, 0.3, 0, 0])
    ang = {}
    for hip, knee, ankle in ((1, 4, 7), (2, 5, 8)):
        ang[hip] = np.stack([-1.1 * bend, z, z], -1)
        ang[knee] = np.stack([1.6 * bend, z, z], -1)
        ang[ankle] = np.stack([-0.5 * bend, z, z], -1)
    for j, k in ((3, 0.25), (6, 0.15), (9, 0.1)):  # the trunk leans forward in the crouch
        ang[j] = np.stack([k * bend, z, z], -1)
    ang[12] = np.stack([-0.2 * bend, z, z], -1)  # and the neck keeps the head level
    for sh, el, sgn in ((16, 18, 1.0), (17, 19, -1.0)):
        ang[sh] = np.stack([arms, z, -sgn * 1.2 * np.ones(n)], -1)
        ang[el] = np.stack([z, -sgn * (0.3 + 0.2 * bend), z], -1)
    bp = _euler(n, ang)
    go = torch.eye(3, dtype=torch.float64).expand(n, 3, 3)
    # root height: feet on the ground (the lower toe at its rest height) except in flight
    bm = body_model.double()
    J = bm(torch.zeros(10, dtype=torch.float64), go, bp, torch.zeros(n, 3, dtype=torch.float64),
           return_vertices=False).joints.numpy()
    rest_toe = bm.rest_joints(torch.zeros(10, dtype=torch.float64))[10, 1].item()
    y = rest_toe - J[:, [10, 11], 1].min(-1)
    flight = (t > 0.65) & (t < 1.05)
    y[flight] += 4.9 * (t[flight] - 0.65) * (1.05 - t[flight])  # a ballistic arc, 0.2 m up
    tr = torch.as_tensor(np.stack([z, y + 1.0, 0.3 * t], -1))
    return go, bp, tr


def _spine_angles(poses):
    """Mean local rotation angle (deg) of the SPINE joints: ``poses (N, 72)`` axis-angle."""
    from smartmocap.body.skeleton import JOINT_INDEX as JI

    aa = poses[:, :66].reshape(-1, 22, 3)
    return {k: float(np.degrees(np.linalg.norm(aa[:, JI[k]], axis=-1)).mean()) for k in SPINE}


@pytest.mark.parametrize("kind", ["walk", "jump"])
def test_cmu_preset_keeps_the_spine_anatomical(tmp_path, body_model, capsys, kind):
    go, bp, tr = (_walk_source if kind == "walk" else _jump_source)(body_model)
    truth = _spine_angles(torch.cat([rot.matrix_to_axis_angle(go)[:, None], rot.matrix_to_axis_angle(bp),
                                     torch.zeros(go.shape[0], 2, 3, dtype=torch.float64)], 1).reshape(-1, 72).numpy())
    assert max(truth.values()) < 15  # the source motion is anatomical
    write_bvh(tmp_path / "01_01.bvh", _cmu_bvh(body_model, go, bp, tr, 120.0))
    bvh = read_bvh(tmp_path / "01_01.bvh")
    assert bvh.fps == 120.0 and "LowerBack" in bvh.names and "Neck1" in bvh.names
    out = tmp_path / "out"
    assert main(["import-bvh", str(tmp_path / "01_01.bvh"), "--preset", "cmu", "--out", str(out),
                 "--threads", "1"]) == 0
    clip = read_amass(out / "01_01.npz")
    assert clip.poses.shape[0] == (go.shape[0] - 1) // 4 + 1  # 120 -> 30 fps
    got = _spine_angles(clip.poses)
    for k in SPINE:
        assert got[k] < 40, (k, got)
    # the spine's bone directions are reported per clip, in the report and in the printed line
    row = next(csv.DictReader(open(out / "import_report.csv")))
    assert float(row["direction_deg_spine"]) < 10
    for c in ("left_leg", "right_leg", "left_arm", "right_arm"):
        assert float(row[f"direction_deg_{c}"]) < 10
    err = capsys.readouterr().err
    assert f"spine {float(row['direction_deg_spine']):.1f}" in err
    if kind == "walk":
        # the preset before the fix (spine2 unmapped) folds the spine on the same clip
        old = tmp_path / "old.yaml"
        old.write_text(yaml.safe_dump(OLD_CMU))
        res = retarget(bvh, load_mapping(old), body_model)
        assert _spine_angles(res.clip.poses)["spine2"] > 90


def test_direction_error_per_chain_adds_up(tmp_path, body_model):
    from smartmocap.body.skeleton import JOINT_INDEX as JI
    from smartmocap.data.retarget import CHAINS, mapped_bones

    go, bp, tr = _jump_source(body_model, n=120)
    bvh = _cmu_bvh(body_model, go, bp, tr, 120.0)
    mapping = load_mapping("cmu")
    res = retarget(bvh, mapping, body_model, RetargetConfig(pose_iters=30))
    assert set(res.direction_deg_chains) == set(CHAINS)
    bones = mapped_bones(mapping)
    counts = {c: sum(1 for j, _, _ in bones if j in {JI[n] for n in CHAINS[c]}) for c in CHAINS}
    assert counts["spine"] == 5 and sum(counts.values()) == len(bones)  # spine1..head all mapped
    total = sum(counts[c] * res.direction_deg_chains[c] for c in CHAINS) / len(bones)
    np.testing.assert_allclose(total, res.direction_deg, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# Flat feet: a skeleton whose toe joints sit lower than the body model's
# ---------------------------------------------------------------------------------------------
def test_flat_foot_rotations_level_the_rest_foot_under_the_bvh_heading():
    rest_ankle = torch.tensor([0.1, 0.07, 0.0], dtype=torch.float64)
    rest_toe = torch.tensor([0.12, 0.03, 0.13], dtype=torch.float64)  # forward +Z, down, Y up
    ankle = torch.tensor([[0.0, 0.0, 0.1], [1.0, 2.0, 0.1]], dtype=torch.float64)
    toe = torch.tensor([[0.0, 0.2, 0.0], [0.9, 2.0, 0.02]], dtype=torch.float64)  # headings +Y, -X
    G = flat_foot_rotations(ankle, toe, rest_ankle, rest_toe)
    assert G.shape == (2, 3, 3)
    assert torch.allclose(G @ G.transpose(-1, -2), torch.eye(3, dtype=torch.float64).expand(2, 3, 3), atol=1e-12)
    assert torch.allclose(torch.det(G), torch.ones(2, dtype=torch.float64), atol=1e-12)
    up = G @ torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    assert torch.allclose(up, torch.tensor([[0.0, 0, 1]] * 2, dtype=torch.float64), atol=1e-12)
    h = torch.nn.functional.normalize(torch.tensor([0.02, 0.0, 0.13], dtype=torch.float64), dim=0)
    heading = G @ h
    assert torch.allclose(heading, torch.tensor([[0.0, 1, 0], [-1.0, 0, 0]], dtype=torch.float64), atol=1e-12)
    # the rest foot's own slope is kept: its toe stays below its ankle by the rest drop
    d = G @ (rest_toe - rest_ankle)
    assert d[:, 2] == pytest.approx([-0.04, -0.04], abs=1e-12)


def test_planted_frames_are_still_feet_on_the_floor():
    n, fps = 60, 30.0
    ankle = np.zeros((n, 3)) + [0.0, 0.0, 0.08]
    toe = np.zeros((n, 3)) + [0.0, 0.13, 0.03]
    ankle[20:40, 1] += np.linspace(0, 1.0, 20)  # a step: 1.5 m/s
    toe[20:40, 1] += np.linspace(0, 1.0, 20)
    toe[45:50, 2] += 0.10  # lifted 10 cm, still
    ankle[45:50, 2] += 0.10
    m = planted_frames(ankle, toe, fps)
    assert m[:19].all() and not m[20:39].any() and not m[45:50].any() and m[51:].all()


def _standing_bvh(body_model, toe_drop_cm, n=60, fps=30.0):
    """SMPL's skeleton standing with level soles and swinging arms, its toe joints moved down by
    ``toe_drop_cm`` (another skeleton's toe placement)."""
    t = np.arange(n) / fps
    aa = np.zeros((n, J22, 3))
    aa[:, 16, 2] = -1.0 + 0.4 * np.sin(2 * np.pi * 0.5 * t)  # shoulders
    aa[:, 17, 2] = 1.0 - 0.4 * np.sin(2 * np.pi * 0.5 * t)
    aa[:, 0, 1] = 0.3
    R = rot.axis_angle_to_matrix(torch.as_tensor(aa))
    bvh, _ = _smpl_bvh(body_model, R, torch.zeros(n, 3, dtype=torch.float64), fps)
    for j in (10, 11):
        bvh.offsets[bvh.names.index(JOINT_NAMES[j])][1] -= toe_drop_cm
    return bvh


@pytest.mark.parametrize("flat", [False, True])
def test_flat_feet_keep_a_standing_heel_on_the_floor(tmp_path, body_model, flat):
    write_bvh(tmp_path / "stand.bvh", _standing_bvh(body_model, toe_drop_cm=3.0))
    mapping = _identity_mapping(tmp_path / "smpl.yaml")
    if flat:
        d = yaml.safe_load(mapping.read_text())
        mapping.write_text(yaml.safe_dump({**d, "flat_feet": True}))
        assert load_mapping(mapping).flat_feet and mapping_to_dict(load_mapping(mapping))["flat_feet"] is True
    out = tmp_path / "out"
    assert main(["import-bvh", str(tmp_path / "stand.bvh"), "--mapping", str(mapping), "--out", str(out),
                 "--threads", "1"]) == 0
    clip = read_amass(out / "stand.npz")
    h = sole_heights(body_model, clip.betas, clip.poses[:, :3], clip.poses[:, 3:66], clip.trans) * 100  # (N, 4) cm
    heel, toe = np.median(h[:, [0, 2]]), np.median(h[:, [1, 3]])
    if flat:  # the sole level: heel and toe on the floor, both feet labelled in contact
        assert abs(heel) < 0.5 and abs(toe) < 0.5
        assert clip.extra["contacts"].all()
    else:  # matching the lowered toes pitches the foot toes-down: the heel 2-3 cm above the toe
        assert heel - toe > 2.0


def test_flat_feet_is_checked(tmp_path):
    for value, match in (("yes", "flat_feet must be true or false"), (True, "flat_feet needs an ankle")):
        p = tmp_path / "m.yaml"
        p.write_text(yaml.safe_dump({"joints": {"pelvis": "Hips", "left_ankle": "Foot_L"}, "flat_feet": value}))
        with pytest.raises(InputError, match=match):
            load_mapping(p)
    assert not load_mapping("cmu").flat_feet and "flat_feet" not in mapping_to_dict(load_mapping("cmu"))


def _jerk(joints, fps):
    """Median joint jerk (m/s^3) of ``joints (N, J, 3)``."""
    return float(np.median(np.linalg.norm(np.diff(joints, n=3, axis=0), axis=-1)) * fps ** 3)


@pytest.mark.parametrize("fixed_rate", [False, True])
def test_an_unmapped_joint_does_not_make_the_import_jitter(tmp_path, body_model, fixed_rate):
    """A person swaying slowly, on another skeleton (bone lengths 0.8-1.2x, offsets moved by ~2 cm),
    spine1 unmapped as in the bandai preset. Adam at a fixed rate keeps stepping ~lr around each
    frame's optimum, the weakly held spine1 most: 34 m/s^3 of jerk on a motion of 0.5. The decayed
    rate (the default) ends the fit at rest: 3.4."""
    n, fps = 90, 30.0
    g = np.random.default_rng(0)
    t = np.arange(n) / fps
    aa = 0.08 * np.sin(2 * np.pi * g.uniform(0.2, 0.5, (J22, 3)) * t[:, None, None] + g.uniform(0, 2 * np.pi, (J22, 3)))
    bvh, _ = _smpl_bvh(body_model, rot.axis_angle_to_matrix(torch.as_tensor(aa)), torch.zeros(n, 3, dtype=torch.float64), fps)
    g = np.random.default_rng(1)
    bvh.offsets[1:] = bvh.offsets[1:] * g.uniform(0.8, 1.2, (len(bvh.offsets) - 1, 1)) + g.normal(0, 2.0, bvh.offsets[1:].shape)
    write_bvh(tmp_path / "sway.bvh", bvh)
    mapping = _identity_mapping(tmp_path / "smpl.yaml")
    d = yaml.safe_load(mapping.read_text())
    del d["joints"]["spine1"]
    mapping.write_text(yaml.safe_dump({**d, "unmapped": ["spine1"]}))
    args = ["--set", "retarget.lr_final=0.01"] if fixed_rate else []
    assert main(["import-bvh", str(tmp_path / "sway.bvh"), "--mapping", str(mapping), "--out", str(tmp_path / "out"),
                 "--threads", "1", *args]) == 0
    joints, _ = _clip_joints(body_model, tmp_path / "out" / "sway.npz")
    source = read_bvh(tmp_path / "sway.bvh")
    assert _jerk(bvh_positions(source)[0].numpy() * 0.01, fps) < 1.0
    if fixed_rate:
        assert _jerk(joints, fps) > 15.0
    else:
        assert _jerk(joints, fps) < 6.0
