"""`smartmocap synth`: whole scenes, their truth, determinism, bad input and the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from smartmocap.cli.main import main
from smartmocap.errors import InputError
from smartmocap.geometry.cameras import project
from smartmocap.io.formats import FORMATS
from smartmocap.io.keypoints import read_openpose_json
from smartmocap.io.results import load_result
from smartmocap.io.sequence import keypoint_file_name, load_sequence
from smartmocap.synth import scene as scene_mod
from smartmocap.synth.rigs import RIGS
from smartmocap.synth.scene import SynthConfig, make_scene

FRAMES = 30


def _project_truth(gt: dict) -> tuple[np.ndarray, np.ndarray]:
    """Project gt keypoints3d with the gt cameras: uv (C,T,K,2), depth (C,T,K)."""
    f64 = torch.float64
    uv, depth = project(torch.as_tensor(gt["keypoints3d"], dtype=f64)[None], torch.as_tensor(gt["R_w2c"], dtype=f64),
                        torch.as_tensor(gt["t_w2c"], dtype=f64), torch.as_tensor(gt["K"], dtype=f64)[:, None])
    return uv.numpy(), depth.numpy()


def _files_obs(out: Path, gt: dict, person: int = 0) -> np.ndarray:
    """The written detections of one person (C,T,K,3), straight from the JSON files."""
    names, fids = gt["camera_names"].tolist(), gt["frame_ids"].tolist()
    K = gt["keypoints3d"].shape[1]
    obs = np.zeros((len(names), len(fids), K, 3), np.float32)
    for c, n in enumerate(names):
        for t, f in enumerate(fids):
            people = read_openpose_json(out / "keypoints" / n / keypoint_file_name(n, f))
            if len(people) > person:
                obs[c, t] = people[person]
    return obs


@pytest.fixture(scope="module")
def noisy_scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("noisy")
    out = {}
    for rig in RIGS:
        cfg = SynthConfig(out=str(root / rig), rig=rig, frames=FRAMES, noise_model="gaussian", noise_px=1.5, drop=0.05,
                          outliers=0.02, seed=7)
        make_scene(cfg)
        out[rig] = root / rig
    return out


@pytest.mark.parametrize("rig", RIGS)
def test_truth_projects_onto_detections_within_noise(noisy_scenes, rig):
    out = noisy_scenes[rig]
    gt = load_result(out / "gt.npz")
    with np.load(out / "gt.npz") as z:
        extra = {k: z[k] for k in ("kp2d_clean", "visible", "dropped", "outlier", "sigma_px", "image_size")}
    uv, depth = _project_truth(gt)
    np.testing.assert_allclose(uv, extra["kp2d_clean"], atol=1e-2, equal_nan=True)
    obs = _files_obs(out, gt)
    np.testing.assert_allclose(obs, gt["kp2d_obs"], atol=1e-4)
    seq = load_sequence(out)  # the input contract reads back, subject tracked
    np.testing.assert_allclose(seq.kp2d_obs, obs, atol=1e-4)
    conf = obs[..., 2]
    vis, dropped, outlier = extra["visible"], extra["dropped"], extra["outlier"]
    # dropped, off-image, behind-camera and counterpart-less keypoints have zero confidence (and 0, 0)
    w, h = extra["image_size"][:, 0, None, None], extra["image_size"][:, 1, None, None]
    with np.errstate(invalid="ignore"):
        off = (depth <= 0) | (uv[..., 0] < -0.5) | (uv[..., 0] > w - 0.5) | (uv[..., 1] < -0.5) | (uv[..., 1] > h - 0.5)
    off |= ~np.isfinite(uv).all(-1)
    assert not (vis & off).any()
    assert (conf[off | dropped] == 0).all() and (obs[off | dropped][:, :2] == 0).all()
    assert (conf[vis & ~dropped] > 0).all()
    assert dropped.any() and vis.mean() > 0.8
    if rig == "phones":  # the subject turns its back to some camera: no face keypoints there
        nose = 0  # BODY_25
        assert (~vis[..., nose] & ~off[..., nose]).any()
    # detections land on the truth within the noise: per-axis errors ~ N(0, sigma = noise / conf)
    normal = vis & ~dropped & ~outlier
    np.testing.assert_allclose(extra["sigma_px"][normal], 1.5 / conf[normal], rtol=1e-4)
    z = (obs[normal][:, :2] - uv[normal]) / extra["sigma_px"][normal][:, None]
    assert 0.85 < z.std() < 1.15 and np.abs(z).max() < 6.0
    shift = np.linalg.norm(obs[outlier][:, :2] - uv[outlier], axis=-1)
    assert outlier.any() and shift.min() > 49.9 and shift.max() < 200.1
    # moving cameras move, static ones do not
    R, t = gt["R_w2c"], gt["t_w2c"]
    centers = -np.einsum("ctji,ctj->cti", R, t)
    for c, moving in enumerate(gt["moving"]):
        if moving:
            assert np.linalg.norm(centers[c] - centers[c, :1], axis=-1).max() > 0.1
        else:
            assert (R[c] == R[c, :1]).all() and (t[c] == t[c, :1]).all()
    cams = yaml.safe_load((out / "cameras.yaml").read_text())["cameras"]
    assert [cams[n]["moving"] for n in gt["camera_names"]] == gt["moving"].tolist()
    assert all("R_w2c" not in v for v in cams.values())  # the truth stays out of the input


@pytest.mark.parametrize("rig", RIGS)
def test_noise_zero_is_exact(tmp_path, noisy_scenes, rig):
    make_scene(SynthConfig(out=str(tmp_path), rig=rig, frames=FRAMES, noise_model="gaussian", noise_px=0.0, drop=0.0,
                           outliers=0.0, seed=7))
    gt = load_result(tmp_path / "gt.npz")
    uv, _ = _project_truth(gt)
    obs = _files_obs(tmp_path, gt)
    with np.load(tmp_path / "gt.npz") as z:
        vis = z["visible"]
    assert (obs[..., 2][vis] > 0).all() and (obs[..., 2][~vis] == 0).all()
    np.testing.assert_allclose(obs[vis][:, :2], uv[vis], atol=1e-3)
    # the noise settings do not change the scene itself
    noisy = load_result(noisy_scenes[rig] / "gt.npz")
    for key in ("R_w2c", "t_w2c", "joints", "body_pose"):
        np.testing.assert_array_equal(gt[key], noisy[key])


def test_truth_is_in_the_ground_frame(noisy_scenes):
    gt = load_result(noisy_scenes["phones"] / "gt.npz")
    j = gt["joints"]
    np.testing.assert_allclose(j[0, 0, :2], 0.0, atol=1e-4)  # origin under the first-frame pelvis
    left = j[0, 1] - j[0, 2]  # body's left, forward = left x up must be +Y
    fwd = np.cross(left, [0, 0, 1])
    assert fwd[1] / np.linalg.norm(fwd) > 0.99
    assert 0.0 <= j[..., 2].min() < 0.15  # feet near the ground, never below it
    assert (gt["t_w2c"] != 0).any() and gt["fps"] == 30.0 and gt["frame_ids"].tolist() == list(range(FRAMES))


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    def files(root):
        return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}

    outs = []
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        make_scene(SynthConfig(out=str(tmp_path / name), rig="phones", frames=FRAMES, seed=seed, distractor=True))
        outs.append(files(tmp_path / name))
    assert outs[0].keys() == outs[1].keys() and len(outs[0]) == 4 * FRAMES + 3
    for k in outs[0]:
        if k != "synth_config.yaml":  # it names its own output folder
            assert outs[0][k] == outs[1][k], k
    assert outs[0]["gt.npz"] != outs[2]["gt.npz"]


def test_distractor_never_replaces_the_subject(tmp_path):
    make_scene(SynthConfig(out=str(tmp_path), rig="static-ring", frames=FRAMES, seed=1, distractor=True,
                           noise_model="gaussian", noise_px=0.0, drop=0.0, outliers=0.0))
    gt = load_result(tmp_path / "gt.npz")
    with np.load(tmp_path / "gt.npz") as z:
        d_joints, vis = z["distractor_joints"], z["visible"]
    gap = np.linalg.norm(d_joints[:, 0, :2] - gt["joints"][:, 0, :2], axis=-1)
    assert gap.min() >= 1.5  # a different person, elsewhere
    uv, _ = _project_truth(gt)
    first, second = _files_obs(tmp_path, gt, 0), _files_obs(tmp_path, gt, 1)
    assert (second[..., 2] > 0).any()  # the distractor is written as a second person
    np.testing.assert_allclose(first[vis][:, :2], uv[vis], atol=1e-3)  # the first is the subject
    both = (second[..., 2] > 0) & vis
    assert np.linalg.norm(second[both][:, :2] - uv[both], axis=-1).min() > 5.0
    seq = load_sequence(tmp_path)  # the tracker follows the subject in every camera
    np.testing.assert_allclose(seq.kp2d_obs[..., :2][vis], uv[vis], atol=1e-3)


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_every_keypoint_format(tmp_path, fmt):
    make_scene(SynthConfig(out=str(tmp_path), rig="mono-static", frames=5, keypoint_format=fmt))
    seq = load_sequence(tmp_path)
    gt = load_result(tmp_path / "gt.npz")
    K = FORMATS[fmt].num_keypoints
    assert seq.keypoint_format.name == fmt and seq.kp2d_obs.shape == (1, 5, K, 3) and gt["keypoints3d"].shape == (5, K, 3)


def test_amass_motion_input(tmp_path):
    from smartmocap.synth.motion import builtin_motion

    m = builtin_motion(40, 60.0)
    poses = np.zeros((40, 156))
    poses[:, :3], poses[:, 3:66] = m.global_orient, m.body_pose
    # put the clip somewhere else in its world: the truth must still be in the ground frame
    np.savez(tmp_path / "clip.npz", poses=poses, trans=m.transl + [5.0, -3.0, 1.0], betas=np.zeros(16),
             mocap_framerate=np.array(60.0))
    out = tmp_path / "scene"
    summary = make_scene(SynthConfig(out=str(out), rig="rich", motion=str(tmp_path / "clip.npz"), frames=100))
    assert summary.num_frames == 20  # 40 frames at 60 fps -> 20 at 30 fps, shorter than asked
    gt = load_result(out / "gt.npz")
    np.testing.assert_allclose(gt["joints"][0, 0, :2], 0.0, atol=1e-4)
    assert abs(gt["joints"][..., 2].min()) < 0.15
    cfg = yaml.safe_load((out / "synth_config.yaml").read_text())
    assert cfg["frames"] == 20 and cfg["_scene"]["motion_source"].endswith("clip.npz") and cfg["rig"] == "rich"


def test_bad_input_one_clear_message(tmp_path, capsys):
    np.savez(tmp_path / "nokeys.npz", poses=np.zeros((5, 72)), trans=np.zeros((5, 3)))
    np.savez(tmp_path / "zero.npz", poses=np.zeros((5, 72)), trans=np.zeros((5, 3)), betas=np.zeros(10),
             mocap_framerate=np.array(0.0))
    cases = [
        (["--motion", str(tmp_path / "nokeys.npz")], "missing key(s) ['betas', 'mocap_framerate']"),
        (["--motion", str(tmp_path / "zero.npz")], "frame rate must be positive (got 0.0)"),
        (["--rig", "tripods"], "unknown rig 'tripods'; known rigs: static-ring, rich"),
        (["--format", "BODY_99"], "unknown keypoint format 'BODY_99'"),
        (["--drop", "1.5"], "drop must be a probability"),
        (["--frames", "0"], "frames must be >= 1"),
        (["--set", "nosie_px=3"], "unknown config key 'nosie_px' (did you mean 'noise_px'?)"),
        (["--set", "frames=many"], "config key 'frames' must be an integer, got 'many'"),
    ]
    for extra, message in cases:
        out = tmp_path / "x"
        assert main(["synth", "--out", str(out), "--frames", "5", *extra] if "--frames" not in extra
                    else ["synth", "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: ") and message in err and len(err.splitlines()) == 1, err
        assert not out.exists()  # nothing written


def test_rig_that_never_sees_the_subject(tmp_path, monkeypatch):
    real = scene_mod.make_rig

    def looking_away(*args, **kwargs):
        rig = real(*args, **kwargs)
        flip = np.diag([-1.0, 1.0, -1.0])  # turn cam2 half way round about its own y axis
        centers = rig.centers_w
        rig.R_w2c[1] = flip @ rig.R_w2c[1]
        rig.t_w2c[1] = -np.einsum("tij,tj->ti", rig.R_w2c[1], centers[1])
        return rig

    monkeypatch.setattr(scene_mod, "make_rig", looking_away)
    with pytest.raises(InputError, match=r"rig 'phones': camera\(s\) cam2 never see the subject"):
        make_scene(SynthConfig(out=str(tmp_path / "s"), rig="phones", frames=5))
    assert not (tmp_path / "s").exists()


def test_overwrite_protection(tmp_path):
    make_scene(SynthConfig(out=str(tmp_path), rig="mono-static", frames=3))
    with pytest.raises(InputError, match=r"already exists \(set overwrite to replace the scene\)"):
        make_scene(SynthConfig(out=str(tmp_path), rig="mono-static", frames=3))
    make_scene(SynthConfig(out=str(tmp_path), rig="mono-moving", frames=4, overwrite=True))
    assert load_result(tmp_path / "gt.npz")["moving"].tolist() == [True]
    assert len(list((tmp_path / "keypoints" / "cam1").glob("*.json"))) == 4


def test_images_render_the_body(tmp_path):
    import cv2

    make_scene(SynthConfig(out=str(tmp_path), rig="mono-moving", frames=2, images=True))
    gt = load_result(tmp_path / "gt.npz")
    uv, _ = _project_truth(gt)
    files = sorted((tmp_path / "images" / "cam1").glob("*.png"))
    assert len(files) == 2
    img = cv2.imread(str(files[0]))
    assert img.shape == (720, 1280, 3)
    seq = load_sequence(tmp_path)
    assert seq.images_dir.get("cam1") is not None
    bg = img[0, 0].astype(int)
    x, y = np.round(uv[0, 0, 8]).astype(int)  # BODY_25 mid_hip lies on the rendered body
    assert np.abs(img[y, x].astype(int) - bg).max() > 20
    mask = (np.abs(img.astype(int) - bg).max(-1) > 20)
    ys, xs = np.nonzero(mask)
    valid = np.isfinite(uv[0, 0]).all(-1)
    assert xs.min() <= uv[0, 0, valid, 0].min() + 15 and xs.max() >= uv[0, 0, valid, 0].max() - 15


def test_cli_synth_then_inspect(tmp_path, capsys):
    out = tmp_path / "X"
    assert main(["synth", "--rig", "phones", "--out", str(out), "--frames", str(FRAMES), "--distractor"]) == 0
    text = capsys.readouterr().out
    assert "cam2: moving" in text and "cam1: static" in text
    assert main(["inspect", str(out)]) == 0
    assert "cam4" in capsys.readouterr().out
    cfg = yaml.safe_load((out / "synth_config.yaml").read_text())
    assert cfg["rig"] == "phones" and cfg["distractor"] is True and cfg["frames"] == FRAMES
    assert not (out / "keypoints" / "gt.npz").exists() and (out / "gt.npz").exists()
    assert main(["synth", "--rig", "phones", "--out", str(out), "--frames", "3"]) == 2  # no silent overwrite
    people = json.loads((out / "keypoints" / "cam1" / keypoint_file_name("cam1", 0)).read_text())["people"]
    assert 1 <= len(people) <= 2


def test_cli_config_file_and_set(tmp_path, capsys):
    """synth_config.yaml loads back as --config; flags and --set override it; the library's
    messages name config fields, not flags."""
    first, second, third = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert main(["synth", "--rig", "mono-static", "--out", str(first), "--frames", "4", "--seed", "3",
                 "--noise-model", "gaussian", "--set", "noise_px=0.5"]) == 0
    cfg = yaml.safe_load((first / "synth_config.yaml").read_text())
    assert (cfg["rig"], cfg["frames"], cfg["seed"], cfg["noise_model"], cfg["noise_px"]) == ("mono-static", 4, 3, "gaussian",
                                                                                              0.5)
    assert cfg["_scene"]["cameras"][0]["name"] == "cam1" and cfg["_scene"]["motion_source"] == "builtin"
    # the same settings from the written config: the same scene
    assert main(["synth", "--config", str(first / "synth_config.yaml"), "--out", str(second)]) == 0
    for f in sorted(p.relative_to(first) for p in first.rglob("*") if p.is_file()):
        if f.name != "synth_config.yaml":  # it names its own output folder
            assert (first / f).read_bytes() == (second / f).read_bytes(), f
    # --set beats the flags, which beat the file
    assert main(["synth", "--config", str(first / "synth_config.yaml"), "--out", str(third), "--seed", "4",
                 "--set", "seed=5", "--set", "frames=3"]) == 0
    cfg = yaml.safe_load((third / "synth_config.yaml").read_text())
    assert (cfg["seed"], cfg["frames"], cfg["out"]) == (5, 3, str(third))
    capsys.readouterr()
    assert main(["synth", "--rig", "phones"]) == 2
    assert "missing required config key 'out': give it with --out" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["synth", "--help-config"])
    assert e.value.code == 0
    listing = capsys.readouterr().out
    assert "noise_px (float; default 2.0)" in listing and "pixel noise std" in listing
    assert "noise_model ('real' | 'gaussian'; default real)" in listing
    # the gaussian model's pixel noise under the (default) real model is an error, not ignored
    assert main(["synth", "--rig", "phones", "--out", str(tmp_path / "d"), "--noise-px", "5"]) == 2
    err = capsys.readouterr().err
    assert "noise_px=5 is used by the gaussian noise model only" in err and "noise_model" in err
    assert not (tmp_path / "d").exists()


def test_library_messages_name_config_fields():
    for kw, message in [({"frames": 0}, "frames must be >= 1"), ({"fps": -1.0}, "fps must be positive"),
                        ({"rig": "static-ring", "num_cameras": 0}, "num_cameras must be >= 1"),
                        ({"noise_px": -1.0}, "noise_px must be >= 0"),
                        ({"noise_model": "gaussian", "noise_px": -1.0}, "noise_px must be >= 0"),
                        ({"noise_px": 4.0}, "noise_px=4 is used by the gaussian noise model only"),
                        ({"noise_model": "laplace"}, "model must be 'gaussian' or 'real'")]:
        with pytest.raises(InputError, match=message) as e:
            scene_mod.validate_config(SynthConfig(out="unused", **kw))
        assert "--" not in str(e.value)
