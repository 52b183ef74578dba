"""The batch BVH importer (smartmocap.data.bvh_import), its workers and resume, and
scripts/import_bandai.py on a fake clone of the Bandai-Namco repository."""

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from smartmocap import config
from smartmocap.body.model import load_body_model
from smartmocap.cli.import_bvh_cmd import config_from_args
from smartmocap.cli.main import build_parser, main
from smartmocap.data.amass import FloorConfig, read_amass
from smartmocap.data.bvh import Bvh, motion_from_rotations, read_bvh, write_bvh
from smartmocap.data.bvh_import import (
    REPORT_COLUMNS,
    BvhImportConfig,
    BvhImportJob,
    OutputsExist,
    SettingsDiffer,
    import_bvh,
)
from smartmocap.data.retarget import RetargetConfig, load_mapping, retarget
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot

ROOT = Path(__file__).resolve().parents[1]

# A skeleton with the Bandai-Namco joint names (the bandai preset maps it): Y up, cm, T-pose,
# facing +Z, left on +X. (name, parent, OFFSET)
BANDAI_LIKE = [
    ("joint_Root", None, (0, 0, 0)), ("Hips", "joint_Root", (0, 95, 0)),
    ("Spine", "Hips", (0, 12, 0)), ("Chest", "Spine", (0, 14, 0)), ("Neck", "Chest", (0, 22, 0)),
    ("Head", "Neck", (0, 9, 0)),
    ("Shoulder_L", "Chest", (4, 18, 0)), ("UpperArm_L", "Shoulder_L", (12, 0, 0)),
    ("LowerArm_L", "UpperArm_L", (28, 0, 0)), ("Hand_L", "LowerArm_L", (24, 0, 0)),
    ("Shoulder_R", "Chest", (-4, 18, 0)), ("UpperArm_R", "Shoulder_R", (-12, 0, 0)),
    ("LowerArm_R", "UpperArm_R", (-28, 0, 0)), ("Hand_R", "LowerArm_R", (-24, 0, 0)),
    ("UpperLeg_L", "Hips", (9, -8, 0)), ("LowerLeg_L", "UpperLeg_L", (0, -40, 0)),
    ("Foot_L", "LowerLeg_L", (0, -41, 0)), ("Toes_L", "Foot_L", (0, -4, 12)),
    ("UpperLeg_R", "Hips", (-9, -8, 0)), ("LowerLeg_R", "UpperLeg_R", (0, -40, 0)),
    ("Foot_R", "LowerLeg_R", (0, -41, 0)), ("Toes_R", "Foot_R", (0, -4, 12)),
]
FAST = ["--pose-iters", "20"]


def _bandai_like(n=30, fps=30.0, seed=0):
    """A small smooth motion on the Bandai-like skeleton (6 channels on the root, 3 elsewhere)."""
    g = np.random.default_rng(seed)
    names = [b[0] for b in BANDAI_LIKE]
    parents = [-1 if b[1] is None else names.index(b[1]) for b in BANDAI_LIKE]
    offsets = np.array([b[2] for b in BANDAI_LIKE], dtype=np.float64)
    t = np.arange(n) / fps
    aa = 0.2 * np.sin(2 * np.pi * g.uniform(0.3, 1.0, (len(names), 3)) * t[:, None, None]
                      + g.uniform(0, 2 * np.pi, (len(names), 3)))
    aa[:, 0] = 0.0
    R = rot.axis_angle_to_matrix(torch.as_tensor(aa))
    channels = [["Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"]] + \
        [["Zrotation", "Xrotation", "Yrotation"]] * (len(names) - 1)
    root = np.stack([20 * t, np.zeros(n), 30 * t], -1)
    ends = {names.index(k): np.array([0.0, 5.0, 0.0]) for k in ("Head", "Hand_L", "Hand_R", "Toes_L", "Toes_R")}
    return Bvh(names, parents, offsets, channels, 1.0 / fps, motion_from_rotations(R, root, channels, offsets), ends)


@pytest.fixture(scope="module")
def body_model():
    return load_body_model("standin")


def _fast_cfg(**kw):
    return BvhImportConfig(retarget=RetargetConfig(pose_iters=20, shape_iters=20), **kw)


def test_library_errors_name_its_arguments(tmp_path, body_model):
    src = tmp_path / "bvh"
    src.mkdir()
    write_bvh(src / "a.bvh", _bandai_like(seed=1))
    write_bvh(src / "short.bvh", _bandai_like(n=10, seed=2))
    out = tmp_path / "out"
    lines = []
    s = import_bvh(src, out, "bandai", body_model, _fast_cfg(), log=lines.append)
    assert (s.fitted, s.skipped, s.failed, s.resumed) == (1, 1, 0, 0)
    assert any("short.bvh" in x and "min_frames = 25" in x for x in lines)
    assert any(x.startswith("a.bvh: 30 frames") and "spine" in x for x in lines)
    with pytest.raises(OutputsExist) as e:
        import_bvh(src, out, "bandai", body_model, _fast_cfg())
    assert "overwrite=True" in e.value.problem and "resume=True" in e.value.problem and "--" not in e.value.problem
    with pytest.raises(InputError, match="fewer than min_frames = 25"):
        import_bvh(src / "short.bvh", tmp_path / "o2", "bandai", body_model, _fast_cfg())
    with pytest.raises(InputError, match=r"^workers must be at least 1 \(got 0\)$"):
        import_bvh(src, tmp_path / "o3", "bandai", body_model, _fast_cfg(workers=0))
    with pytest.raises(InputError, match=r"^retarget.lr_final must be positive and at most retarget.lr \(0.01\) \(got 0.1\)$"):
        import_bvh(src, tmp_path / "o3", "bandai", body_model,
                   BvhImportConfig(retarget=RetargetConfig(pose_iters=20, shape_iters=20, lr_final=0.1)))
    with pytest.raises(InputError, match="exclude each other"):
        import_bvh(src, out, "bandai", body_model, _fast_cfg(), overwrite=True, resume=True)
    assert not (tmp_path / "o2").exists() and not (tmp_path / "o3").exists()


def test_workers_write_per_clip_and_resume(tmp_path, body_model):
    src = tmp_path / "bvh"
    src.mkdir()
    for k in range(3):
        write_bvh(src / f"c{k}.bvh", _bandai_like(seed=10 + k))
    one = import_bvh(src, tmp_path / "one", "bandai", body_model, _fast_cfg(threads=1))
    two = import_bvh(src, tmp_path / "two", "bandai", body_model, _fast_cfg(workers=2))
    assert one.fitted == two.fitted == 3
    for k in range(3):  # the same fit in a worker process (one thread) as here
        a, b = read_amass(tmp_path / "one" / f"c{k}.npz"), read_amass(tmp_path / "two" / f"c{k}.npz")
        np.testing.assert_allclose(a.poses, b.poses, atol=1e-4)
        assert b.extra["contacts"].shape == (30, 4)
    rows = list(csv.DictReader(open(tmp_path / "two" / "import_report.csv")))
    assert list(rows[0]) == REPORT_COLUMNS and [r["clip"] for r in rows] == ["c0.bvh", "c1.bvh", "c2.bvh"]
    assert all(r["status"] == "ok" and r["direction_deg_spine"] and r["direction_deg_left_leg"] for r in rows)
    # an interrupted import: one clip missing; resume fits only it and keeps the others' files
    out = tmp_path / "two"
    (out / "c1.npz").unlink()
    kept = {k: (out / f"c{k}.npz").stat().st_mtime_ns for k in (0, 2)}
    lines = []
    s = import_bvh(src, out, "bandai", body_model, _fast_cfg(workers=2), resume=True, log=lines.append)
    assert (s.fitted, s.resumed) == (1, 2)
    assert [x.split(":")[0] for x in lines] == ["c1.bvh"]
    assert {k: (out / f"c{k}.npz").stat().st_mtime_ns for k in (0, 2)} == kept
    rows2 = list(csv.DictReader(open(out / "import_report.csv")))
    assert [r["status"] for r in rows2] == ["ok"] * 3
    assert rows2[0] == rows[0] and rows2[2] == rows[2]  # the earlier rows of the kept clips
    # resuming with other settings is refused, naming them; without resume nothing is replaced
    with pytest.raises(InputError, match=r"retarget.pose_iters \(20 -> 25\)"):
        import_bvh(src, out, "bandai", body_model,
                   BvhImportConfig(retarget=RetargetConfig(pose_iters=25, shape_iters=20)), resume=True)
    with pytest.raises(OutputsExist):
        import_bvh(src, out, "bandai", body_model, _fast_cfg())


def test_cli_workers_resume_and_messages(tmp_path, capsys):
    src = tmp_path / "bvh"
    src.mkdir()
    for k in range(2):
        write_bvh(src / f"c{k}.bvh", _bandai_like(seed=20 + k))
    out = tmp_path / "out"
    args = ["import-bvh", str(src), "--preset", "bandai", "--out", str(out), *FAST]
    assert main(args + ["--workers", "2"]) == 0
    cap = capsys.readouterr()
    assert "imported 2 clip(s)" in cap.out and "spine" in cap.out
    assert "c0.bvh: 30 frames" in cap.err and "bone directions" in cap.err
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--overwrite" in err and "--resume" in err and "overwrite=True" not in err
    (out / "c0.npz").unlink()
    assert main(args + ["--resume"]) == 0
    assert "imported 1 clip(s), kept 1 from before" in capsys.readouterr().out
    with pytest.raises(SystemExit):  # argparse: not allowed together
        main(args + ["--resume", "--overwrite"])
    assert main(args + ["--workers", "0"]) == 2
    assert "workers (--workers) must be at least 1 (got 0)" in capsys.readouterr().err


def _parse(argv):
    return build_parser(argv).parse_args(argv)


def test_every_config_field_is_documented(capsys):
    for cls in (BvhImportJob, BvhImportConfig, RetargetConfig, FloorConfig):
        assert all(config.field_docs(cls).values()), cls
        assert all(fi.doc for fi in config.describe(cls)), cls
    with pytest.raises(SystemExit):
        main(["import-bvh", "--help-config"])
    listing = capsys.readouterr().out
    assert "retarget.pose_iters (int; default 250)" in listing and "retarget.floor.rest_speed" in listing
    assert "input (str; required)" in listing and "mapping (str; default bandai)" in listing


def test_cli_set_reaches_the_fit_and_the_stored_config(tmp_path, body_model, capsys):
    """--set retarget.pose_iters=1 (over --pose-iters 20) is what the fit runs and what
    config.yaml stores; the stored config loads back with --config to an equal config and
    resumes; an unknown key is one error line naming it, before any work."""
    src = tmp_path / "bvh"
    src.mkdir()
    write_bvh(src / "c0.bvh", _bandai_like(seed=40))
    out = tmp_path / "out"
    argv = ["import-bvh", str(src), "--out", str(out), *FAST, "--set", "retarget.pose_iters=1",
            "--set", "retarget.shape_iters=5", "--set", "retarget.floor.rest_speed=0.3"]
    assert main(argv) == 0
    capsys.readouterr()
    stored = yaml.safe_load((out / "config.yaml").read_text())
    assert stored["retarget"]["pose_iters"] == 1 and stored["retarget"]["floor"]["rest_speed"] == 0.3
    assert stored["_command"] == "import-bvh" and stored["_mapping"]["name"] == "bandai"
    # the behaviour: the written clip is the library's fit with those settings, not with 20 iterations
    rcfg = RetargetConfig(pose_iters=1, shape_iters=5, floor=FloorConfig(rest_speed=0.3))
    want = retarget(read_bvh(src / "c0.bvh"), load_mapping("bandai"), body_model, rcfg)
    got = read_amass(out / "c0.npz")
    np.testing.assert_allclose(got.poses, want.clip.poses, atol=1e-5)
    other = retarget(read_bvh(src / "c0.bvh"), load_mapping("bandai"), body_model,
                     RetargetConfig(pose_iters=20, shape_iters=5, floor=FloorConfig(rest_speed=0.3)))
    assert np.abs(got.poses - other.clip.poses).max() > 1e-3
    # the written config loads back (library and --config) to the config the command resolved
    resolved = config_from_args(_parse(argv))
    assert isinstance(resolved, BvhImportJob) and resolved.retarget.pose_iters == 1
    assert config.load(BvhImportJob, out / "config.yaml") == resolved
    assert config_from_args(_parse(["import-bvh", "--config", str(out / "config.yaml")])) == resolved
    # ... and resumes from it alone; other settings are refused, naming the key and the CLI flags
    assert main(["import-bvh", "--config", str(out / "config.yaml"), "--resume"]) == 0
    assert "imported 0 clip(s), kept 1 from before" in capsys.readouterr().out
    assert main(["import-bvh", "--config", str(out / "config.yaml"), "--resume", "--pose-iters", "2"]) == 2
    err = capsys.readouterr().err
    assert "retarget.pose_iters (1 -> 2)" in err and "--overwrite" in err and "overwrite=True" not in err
    # unknown key: one line naming it (and the close match), nothing written
    out2 = tmp_path / "out2"
    assert main(["import-bvh", str(src), "--out", str(out2), "--set", "retarget.pose_iter=5"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "unknown config key 'retarget.pose_iter' (did you mean 'retarget.pose_iters'?)" in err
    assert not out2.exists()
    assert main(["import-bvh", str(src), "--out", str(out2), "--set", "min_frames=0"]) == 2
    assert "min_frames (--min-frames) must be at least 1 (got 0)" in capsys.readouterr().err
    assert main(["import-bvh", "--out", str(out2)]) == 2
    assert "give the BVH file or folder" in capsys.readouterr().err
    assert main(["import-bvh", str(src)]) == 2
    assert "missing required config key 'out': give it with --out" in capsys.readouterr().err


def test_resume_reads_the_earlier_config_layout(tmp_path, body_model):
    """config.yaml of imports before the config system (the mapping under ``mapping``) resumes."""
    src = tmp_path / "bvh"
    src.mkdir()
    write_bvh(src / "c0.bvh", _bandai_like(seed=41))
    out = tmp_path / "out"
    import_bvh(src, out, "bandai", body_model, _fast_cfg())
    new = yaml.safe_load((out / "config.yaml").read_text())
    old = {"command": "import-bvh", "input": str(src), "out": str(out), "body_model": "standin",
           "min_frames": 25, "mapping": new["_mapping"], "mapping_source": "x", "retarget": new["retarget"]}
    (out / "config.yaml").write_text(yaml.safe_dump(old, sort_keys=False))
    assert import_bvh(src, out, "bandai", body_model, _fast_cfg(), resume=True).resumed == 1
    (out / "config.yaml").write_text(yaml.safe_dump(old, sort_keys=False))
    with pytest.raises(SettingsDiffer, match=r"min_frames \(25 -> 26\)") as e:
        import_bvh(src, out, "bandai", body_model, _fast_cfg(min_frames=26), resume=True)
    assert e.value.differences == ["min_frames (25 -> 26)"] and "--" not in e.value.problem


def _load_script():
    spec = importlib.util.spec_from_file_location("import_bandai", ROOT / "scripts" / "import_bandai.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fake_clone(root):
    for k, name in ((1, "dataset-1_walk_normal_001"), (2, "dataset-2_walk_normal_001")):
        d = root / "dataset" / f"Bandai-Namco-Research-Motiondataset-{k}" / "data"
        d.mkdir(parents=True)
        write_bvh(d / f"{name}.bvh", _bandai_like(seed=30 + k))
        (d / f"{name}.json").write_text("{}")  # the repository keeps a JSON beside each BVH
    return root


def test_import_bandai_script_on_a_fake_clone(tmp_path, capsys):
    script = _load_script()
    with pytest.raises(SystemExit) as e:
        script.main(["--help"])
    assert e.value.code == 0
    help_text = capsys.readouterr().out
    assert "--repo" in help_text and "--workers" in help_text and "bandai2_processed" in help_text
    repo = _fake_clone(tmp_path / "clone")
    out = tmp_path / "data"
    assert script.main(["--repo", str(repo), "--out", str(out), "--workers", "1", "--threads", "1", *FAST]) == 0
    cap = capsys.readouterr()
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*.npz")) == [
        "bandai2_processed/dataset-2_walk_normal_001.npz", "bandai_processed/dataset-1_walk_normal_001.npz"]
    for d in ("bandai_processed", "bandai2_processed"):
        rows = list(csv.DictReader(open(out / d / "import_report.csv")))
        assert [r["status"] for r in rows] == ["ok"]
        assert (out / d / "config.yaml").read_text().count("name: bandai") == 1
    assert cap.out.count("imported 1 clip(s)") == 2
    assert "import-bvh bandai2_processed" in cap.err  # the progress bar of each dataset
    # run again: refused before any work, naming --overwrite; --resume keeps everything
    assert script.main(["--repo", str(repo), "--out", str(out), *FAST]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert script.main(["--repo", str(repo), "--out", str(out), "--resume", *FAST]) == 0
    assert capsys.readouterr().out.count("imported 0 clip(s), kept 1 from before") == 2


def test_import_bandai_script_checks_both_datasets_first(tmp_path, capsys):
    script = _load_script()
    repo = _fake_clone(tmp_path / "clone")
    d2 = repo / "dataset" / "Bandai-Namco-Research-Motiondataset-2" / "data"
    for f in d2.iterdir():
        f.unlink()
    d2.rmdir()
    (d2.parent / "data.zip").write_bytes(b"PK")
    out = tmp_path / "data"
    assert script.main(["--repo", str(repo), "--out", str(out), *FAST]) == 2
    err = capsys.readouterr().err
    assert "Bandai-Namco-Research-Motiondataset-2/data" in err and "unzip data.zip" in err
    assert not out.exists()  # dataset 1 was not imported either
    assert script.main(["--repo", str(tmp_path), "--out", str(out)]) == 2
    assert "no dataset/ folder" in capsys.readouterr().err
