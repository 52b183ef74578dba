"""AMASS reader and HuMoR-style preprocessing, on files the tests write in AMASS layout."""

import csv
import math

import numpy as np
import pytest
import torch

from smartmocap.body.model import load_body_model
from smartmocap.cli.main import main
from smartmocap.data.amass import (
    CONTACT_JOINTS,
    DEFAULT_FPS_FIXES,
    AmassClip,
    AmassConfig,
    ClipRejected,
    FloorConfig,
    cluster_1d,
    estimate_floor,
    excluded,
    fixed_frame_rate,
    foot_contacts,
    joint_speeds,
    preprocess_clip,
    read_amass,
    resample_clip,
    resample_rotations,
    write_clip,
)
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
    assert out.extra["contacts"].shape == (out.poses.shape[0], 4) and out.extra["contacts"].dtype == bool
    # a body standing on flat feet (gliding at 0.3 m/s, under the static speed): its mesh touches
    # z = 0 and all four foot joints are in contact
    still = preprocess_clip(read_amass(_write_amass(tmp_path / "s.npz", n=481, z0=0.7, walk=False)), body_model)
    aa = torch.as_tensor(still.poses[:, :66].reshape(-1, 22, 3), dtype=torch.float32)
    R = rot.axis_angle_to_matrix(aa)
    v = body_model(torch.zeros(10), R[:, 0], R[:, 1:], torch.as_tensor(still.trans, dtype=torch.float32)).vertices
    assert v[..., 2].min().item() == pytest.approx(0.0, abs=0.002)
    assert still.extra["contacts"].all()
    # the same motion at another height gives the same output
    out2 = preprocess_clip(read_amass(_write_amass(tmp_path / "b.npz", n=481, z0=-0.3)), body_model)
    np.testing.assert_allclose(out2.trans, out.trans, atol=1e-4)
    np.testing.assert_array_equal(out2.extra["contacts"], out.extra["contacts"])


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
    # HuMoR's BioMotionLab_NTroje rule: the file name's second "_" word is treadmill or normal
    assert excluded("BioMotionLab_NTroje/rub001/0005_treadmill_fast_poses.npz", pats)
    assert excluded("BioMotionLab_NTroje/rub012/0027_normal_walk2_poses.npz", pats)
    assert excluded("BMLrub/rub012/0027_normal_walk2_poses.npz", pats)  # AMASS's later name of the set
    assert excluded("BioMotionLab_NTroje/rub012/0008_abnormal_walk1_poses.npz", pats) is None
    assert excluded("BioMotionLab_NTroje/rub012/0009_walk_normal_poses.npz", pats) is None  # third word
    assert excluded("BioMotionLab_NTroje/0027_normal_walk2_poses.npz", pats) is None  # not in a subject folder
    # HuMoR's MPI_HDM05 rule: dg/HDM_dg_07-01* is inline skating
    assert excluded("MPI_HDM05/dg/HDM_dg_07-01_01_120_poses.npz", pats) == "MPI_HDM05/dg/HDM_dg_07-01*"
    assert excluded("/data/AMASS/MPI_HDM05/dg/HDM_dg_07-01_03_120_poses.npz", pats)  # absolute path
    assert excluded("MPI_HDM05/dg/HDM_dg_07-02_01_120_poses.npz", pats) is None
    assert excluded("MPI_HDM05/bk/HDM_bk_07-01_01_120_poses.npz", pats) is None
    assert excluded("CMU/01/01_01_poses.npz", pats) is None
    assert excluded("KIT/3/normal_walk_poses.npz", pats) is None  # the normal_ filter is scoped
    # globs match whole path components: *normal_* does not catch abnormal_, * stays in a component
    assert excluded("X/s1/0008_normal_walk_poses.npz", ["*_normal_*"]) == "*_normal_*"
    assert excluded("X/s1/0008_abnormal_walk_poses.npz", ["*_normal_*"]) is None
    assert excluded("a/b/c.npz", ["a*c.npz"]) is None
    assert excluded("CMU/01/01_01_poses.npz", ["cmu/01"]) == "cmu/01"
    assert excluded("CMU/011/011_01_poses.npz", ["cmu/01"]) is None
    assert excluded("CMU/01/01_01_poses.npz", ["re:^cmu/0[0-9]/"]) == "re:^cmu/0[0-9]/"


def test_frame_rate_fixes(tmp_path, body_model, capsys):
    fixes = AmassConfig().fps_fixes
    assert fixes == DEFAULT_FPS_FIXES
    hb_path = "BMLhandball/S01_Expert/Trial_upper_left_011_poses.npz"
    assert fixed_frame_rate(hb_path, 120.0, fixes) == (240.0, "BMLhandball")
    assert fixed_frame_rate("/d/MPI_mosh/20160930_50032/punch_poses.npz", 120.0, fixes) == (59.0, "20160930_50032")
    assert fixed_frame_rate("MPI_mosh/20161014_50033/run_poses.npz", 100.0, fixes) == (59.0, "20161014_50033")
    assert fixed_frame_rate("MPI_mosh/50020/run_poses.npz", 120.0, fixes) == (120.0, None)
    assert fixed_frame_rate("CMU/01/01_01_poses.npz", 120.0, fixes) == (120.0, None)
    # a BMLhandball file that says 120 fps is read as 240 fps: half the duration at 30 fps
    root = tmp_path / "amass"
    (root / "BMLhandball" / "S01_Expert").mkdir(parents=True)
    (root / "CMU" / "01").mkdir(parents=True)
    _write_amass(root / "BMLhandball" / "S01_Expert" / "Trial_011_poses.npz", n=961, fps=120.0)
    _write_amass(root / "CMU" / "01" / "01_01_poses.npz", n=961, fps=120.0)
    hb = preprocess_clip(read_amass(root / "BMLhandball" / "S01_Expert" / "Trial_011_poses.npz"), body_model,
                         path=root / "BMLhandball" / "S01_Expert" / "Trial_011_poses.npz")
    n30 = 961 // 8 + 1  # 4 s at 240 fps -> 121 frames at 30 fps
    assert hb.poses.shape[0] == n30 - 2 * int(n30 * 0.1)
    out = tmp_path / "out"
    assert main(["import-amass", str(root), "--out", str(out), "--body-model", "standin"]) == 0
    rows = {r["clip"]: r for r in csv.DictReader(open(out / "import_report.csv"))}
    assert rows["BMLhandball/S01_Expert/Trial_011_poses.npz"]["source_fps"].startswith("240 (file says 120")
    assert rows["BMLhandball/S01_Expert/Trial_011_poses.npz"]["frames"] == str(hb.poses.shape[0])
    assert rows["CMU/01/01_01_poses.npz"]["source_fps"] == "120"
    n30 = 961 // 4 + 1
    assert rows["CMU/01/01_01_poses.npz"]["frames"] == str(n30 - 2 * int(n30 * 0.1))


def _stepping_toes(n_cycles=6, fps=30.0, h=0.30, seed=0):
    """Toe trajectories (N, 2, 3) of alternating steps: each foot rests 0.5 s at toe height ``h``
    (1 mm jitter) while the other swings forward at ~1 m/s, lifted up to 10 cm."""
    g = np.random.default_rng(seed)
    half = int(0.5 * fps)
    toes, x = [], np.array([0.0, 0.0])
    for c in range(n_cycles):
        for k in range(half):
            frame = np.zeros((2, 3))
            for foot in (0, 1):
                swing = (c + foot) % 2 == 0
                u = k / half
                xf = x[foot] + (0.5 * u if swing else 0.0)
                zf = h + (0.10 * np.sin(np.pi * u) if swing else g.uniform(-0.001, 0.001))
                frame[foot] = [0.15 * (foot - 0.5), xf, zf]
            toes.append(frame)
        for foot in (0, 1):
            if (c + foot) % 2 == 0:
                x[foot] += 0.5
    return np.array(toes)


def test_floor_from_static_toe_clusters():
    sole = 0.02
    toes = _stepping_toes(h=0.30)
    # a resting toe's marker drifting down slowly (0.18 m/s) through 12 heights 6 mm apart (7 % of
    # the frames): isolated static heights, noise to the clustering, where a low percentile of
    # the heights would put the floor
    toes[16:28, 0, 2] = 0.30 - 0.006 * np.arange(1, 13)
    floor, raised = estimate_floor(toes, 30.0, sole)
    assert floor == pytest.approx(0.30 - sole, abs=0.0015) and raised == 0.0
    assert np.percentile(toes[..., 2].min(-1), 5.0) - sole < floor - 0.02
    # then both feet rest 1 s on a box 0.2 m high, the pelvis 0.2 m higher: raised terrain
    n = toes.shape[0]
    box = np.repeat(toes[-1:], 30, 0)
    box[..., 2] = 0.50
    t2 = np.concatenate([toes, box], 0)
    root = np.full(t2.shape[0], 0.95)
    root[n:] = 1.15
    floor2, raised2 = estimate_floor(t2, 30.0, sole, root_z=root)
    assert floor2 == pytest.approx(floor, abs=5e-4)  # the floor cluster less its last frame
    n_static = int((joint_speeds(t2, 30.0) < 0.6).sum())
    assert raised2 == pytest.approx(60 / n_static)  # both toes' 30 frames on the box
    # ... but not when the pelvis stays at its height (one foot lifted onto the box, say)
    assert estimate_floor(t2, 30.0, sole, root_z=np.full(t2.shape[0], 0.95))[1] == 0.0
    # ... nor when the raised rest is shorter than 0.25 s (7 static heights at 30 fps)
    short = np.concatenate([toes, box[:3]], 0)
    assert estimate_floor(short, 30.0, sole, root_z=np.r_[np.full(n, 0.95), np.full(3, 1.15)])[1] == 0.0
    # a toe never static: the fallback percentile of the lower toe
    fast = np.zeros((50, 2, 3))
    fast[:, :, 1] = np.arange(50)[:, None] * 0.1  # 3 m/s
    fast[:, :, 2] = 0.1
    assert estimate_floor(fast, 30.0, sole) == (pytest.approx(0.1 - sole), 0.0)


def test_cluster_1d_is_dbscan_in_one_dimension():
    v = np.array([0.0, 0.001, 0.002, 0.003, 0.5, 0.501, 0.502, 0.2, 0.0075, 0.3, 0.304])
    lab = cluster_1d(v, eps=0.005, min_samples=3)
    # two dense groups, a border point (0.0075: within eps of core 0.003, only 2 neighbours of its
    # own), and noise (0.2; 0.3 and 0.304 are only 2 together)
    np.testing.assert_array_equal(lab, [0, 0, 0, 0, 1, 1, 1, -1, 0, -1, -1])


def test_foot_contacts_on_a_synthetic_foot():
    fps, rest = 30.0, 0.02  # the resting toe joint is 2 cm above the floor
    n = 50
    joints = np.zeros((n, 22, 3))
    joints[..., 2] = 1.0  # every other joint is high
    lt, la = 10, 7  # left_foot (toe), left_ankle
    z = np.full(n, rest)
    y = np.zeros(n)
    y[10:20] = np.arange(10) / fps * 1.0  # frames 10-19: sliding at 1 m/s on the floor
    y[20:] = y[19]
    z[20:30] = rest + 0.10  # frames 20-29: held still 10 cm up
    z[30:40] = rest + 0.03  # frames 30-39: still, 3 cm up (under the toe's 4 cm)
    z[40:] = rest + 0.05  # frames 40-49: still, 5 cm up (over the toe's, under the ankle's 8 cm)
    joints[:, lt, 1], joints[:, lt, 2] = y, z
    joints[:, la, 1], joints[:, la, 2] = y, z
    c = foot_contacts(joints, fps, rest)
    assert c.shape == (n, 4) and c.dtype == bool and CONTACT_JOINTS[:2] == ("left_ankle", "left_foot")
    toe, ankle = c[:, 1], c[:, 0]
    inner = lambda a, b: slice(a + 1, b - 1)  # noqa: E731 - skip the frames at a phase change
    assert toe[inner(0, 10)].all() and ankle[inner(0, 10)].all()
    assert not toe[inner(10, 20)].any() and not ankle[inner(10, 20)].any()  # too fast
    assert not toe[inner(20, 30)].any() and not ankle[inner(20, 30)].any()  # too high
    assert toe[inner(30, 40)].all() and ankle[inner(30, 40)].all()
    assert not toe[inner(40, 50)].any() and ankle[inner(40, 50)].all()  # toe limit 4 cm, ankle 8 cm
    assert not c[:, 2:].any()  # the right foot joints are 1 m up


def test_contacts_round_trip_and_old_clips_load(tmp_path):
    n = 12
    c = np.zeros((n, 4), dtype=bool)
    c[::3, 1] = True
    clip = AmassClip(np.zeros((n, 72)), np.zeros((n, 3)), np.zeros(10), "neutral", 30.0, {"contacts": c})
    write_clip(tmp_path / "c.npz", clip)
    back = read_amass(tmp_path / "c.npz")
    assert back.extra["contacts"].dtype == bool
    np.testing.assert_array_equal(back.extra["contacts"], c)
    assert not list(tmp_path.glob(".*tmp"))  # the temporary file was renamed
    # resampling picks the nearest frame's labels; 30 -> 15 fps keeps every other frame
    np.testing.assert_array_equal(resample_clip(back, 15.0).extra["contacts"], c[::2])
    old = read_amass(_write_amass(tmp_path / "old.npz"))  # no contacts key
    assert "contacts" not in old.extra
    np.savez(tmp_path / "bad.npz", poses=np.zeros((n, 72)), trans=np.zeros((n, 3)), mocap_framerate=30.0,
             contacts=np.zeros((n, 3)))
    with pytest.raises(InputError, match="'contacts' has shape"):
        read_amass(tmp_path / "bad.npz")


def test_import_amass_needs_a_body_model(tmp_path, capsys):
    root = tmp_path / "amass"
    (root / "CMU" / "01").mkdir(parents=True)
    _write_amass(root / "CMU" / "01" / "01_01_poses.npz")
    out = tmp_path / "out"
    assert main(["import-amass", str(root), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--body-model is required" in err and err.count("error:") == 1
    assert not out.exists()  # nothing done


def test_import_amass_command(tmp_path, body_model, capsys):
    root = tmp_path / "amass"
    (root / "CMU" / "01").mkdir(parents=True)
    (root / "BioMotionLab_NTroje" / "rub001").mkdir(parents=True)
    _write_amass(root / "CMU" / "01" / "01_01_poses.npz")
    _write_amass(root / "BioMotionLab_NTroje" / "rub001" / "0001_treadmill_norm_poses.npz")
    _write_amass(root / "CMU" / "01" / "01_02_poses.npz", n=100)
    (root / "CMU" / "01" / "broken_poses.npz").write_bytes(b"x")
    out = tmp_path / "out"
    assert main(["import-amass", str(root), "--out", str(out), "--body-model", "standin"]) == 0
    err = capsys.readouterr().err
    assert "broken_poses.npz" in err
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*.npz")) == ["CMU/01/01_01_poses.npz"]
    rows = {r["clip"]: r["status"] for r in csv.DictReader(open(out / "import_report.csv"))}
    assert rows["BioMotionLab_NTroje/rub001/0001_treadmill_norm_poses.npz"].startswith("excluded")
    assert rows["CMU/01/01_02_poses.npz"].startswith("rejected")
    clip = read_amass(out / "CMU" / "01" / "01_01_poses.npz")
    assert clip.fps == 30.0 and clip.poses.shape[1] == 72
    assert (out / "config.yaml").exists()
    assert main(["import-amass", str(root), "--out", str(out), "--body-model", "standin"]) == 2  # no overwrite
    assert main(["import-amass", str(root / "CMU" / "01" / "01_02_poses.npz"), "--out", str(tmp_path / "o2"),
                 "--body-model", "standin"]) == 2
    assert "rejected" in capsys.readouterr().err


def test_import_amass_config_set_and_round_trip(tmp_path, capsys):
    """--set reaches the preprocessing (exclude, floor.*) and config.yaml; the file loads back
    with --config to an equal config; a bad key or value is one line naming it."""
    import yaml

    from smartmocap import config
    from smartmocap.cli.import_amass_cmd import AmassImportJob, resolve_config
    from smartmocap.cli.main import build_parser

    for cls in (AmassImportJob, AmassConfig, FloorConfig):
        assert all(config.field_docs(cls).values()) and all(fi.doc for fi in config.describe(cls)), cls
    root = tmp_path / "amass"
    (root / "CMU" / "01").mkdir(parents=True)
    (root / "BioMotionLab_NTroje" / "rub001").mkdir(parents=True)
    _write_amass(root / "CMU" / "01" / "01_01_poses.npz")
    _write_amass(root / "BioMotionLab_NTroje" / "rub001" / "0001_treadmill_norm_poses.npz")
    out = tmp_path / "out"
    argv = ["import-amass", str(root), "--out", str(out), "--body-model", "standin", "--terrain-height", "0.05",
            "--set", "exclude=[]", "--set", "floor.rest_speed=0.3", "--set", "floor.terrain_height=0.06"]
    assert main(argv) == 0
    rows = {r["clip"]: r["status"] for r in csv.DictReader(open(out / "import_report.csv"))}
    assert rows["BioMotionLab_NTroje/rub001/0001_treadmill_norm_poses.npz"] == "ok"  # nothing excluded
    stored = yaml.safe_load((out / "config.yaml").read_text())
    assert stored["exclude"] == [] and stored["floor"]["rest_speed"] == 0.3 and stored["_command"] == "import-amass"
    assert stored["floor"]["terrain_height"] == 0.06  # --set beats the shortcut flag
    resolved = resolve_config(build_parser(argv).parse_args(argv))
    assert config.load(AmassImportJob, out / "config.yaml") == resolved
    again = ["import-amass", "--config", str(out / "config.yaml")]
    assert resolve_config(build_parser(again).parse_args(again)) == resolved
    capsys.readouterr()
    # rerun from the stored config into another folder: the same settings and clips
    out2 = tmp_path / "out2"
    assert main(again + ["--out", str(out2)]) == 0
    assert config.load(AmassImportJob, out2 / "config.yaml") == AmassImportJob(**{**vars(resolved), "out": str(out2)})
    assert sorted(p.name for p in out2.rglob("*.npz")) == sorted(p.name for p in out.rglob("*.npz"))
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["import-amass", str(root), "--out", str(bad), "--body-model", "standin",
                 "--set", "floor.rest_sped=1"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "unknown config key 'floor.rest_sped' (did you mean 'floor.rest_speed'?)" in err
    assert main(["import-amass", str(root), "--out", str(bad), "--body-model", "standin",
                 "--set", "trim_fraction=0.5"]) == 2
    assert "trim_fraction (--trim) must be in [0, 0.5) (got 0.5)" in capsys.readouterr().err
    assert not bad.exists()
