"""The fitter end to end (`smartmocap fit`): a tiny synthetic fit, stage outputs, static cameras,
bad input, --resume, the initialization from per-view estimates."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from smartmocap import config
from smartmocap.cli.main import main
from smartmocap.errors import InputError
from smartmocap.eval.world import world_errors
from smartmocap.fitting.config import FitConfig, default_fit_config
from smartmocap.fitting.fit import StageEvent, fit, stage_names
from smartmocap.io.results import load_result
from smartmocap.synth.scene import SynthConfig, make_scene


def _fast_cfg(seq: Path, out: Path, **kw) -> FitConfig:
    cfg = default_fit_config(str(seq), str(out), progress=False, **kw)
    for stage, iters in (("chunks", (15, 15, 30)), ("stitched", (15,)), ("final", (30, 2)), ("smooth", (3,))):
        for ph, n in zip(getattr(cfg, stage).phases, iters):
            ph.iters = n
    cfg.validate()
    return cfg


@pytest.fixture(scope="module")
def ring3(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ring3") / "scene"
    # a known 2 px noise: with the real detector model (synth's default) three cameras over 40 frames
    # are placed only to 0.3-0.8 m (measured; benchmarks/fit.py measures that model on 150 frames)
    make_scene(SynthConfig(out=str(out), rig="static-ring", num_cameras=3, frames=40, seed=2, noise_model="gaussian"))
    return out


@pytest.fixture(scope="module")
def ring3_fit(ring3, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ring3_fit") / "fit"
    fit(_fast_cfg(ring3, out))
    return out


def test_tiny_three_camera_fit_recovers_the_cameras(ring3, ring3_fit):
    gt = np.load(ring3 / "gt.npz")
    res = load_result(ring3_fit / "result.npz")  # passes the schema check
    e = world_errors(res, gt)
    init = world_errors(load_result(ring3_fit / "stages" / "0_init.npz"), gt)
    # cameras ~6 m from the subject: centres within 40 cm and 0.1 rad after a similarity alignment
    assert max(e["camera_position_cm"]) < 40.0, e
    assert max(e["camera_orientation_rad"]) < 0.1, e
    assert e["w_mpjpe_cm"] < 10.0 and 0.85 < e["scale"] < 1.15, e
    assert e["w_mpjpe_cm"] < init["w_mpjpe_cm"]  # the optimization improves on its initialization


def test_result_stands_on_its_ground_with_contacts(ring3, ring3_fit):
    """The result's world is levelled on its planted feet: contacts written, planted soles at z ~ 0."""
    from smartmocap.body.model import load_body_model
    from smartmocap.data.amass import sole_heights

    res = load_result(ring3_fit / "result.npz")
    c = res["contacts"]
    assert c.shape == (res["joints"].shape[0], 4) and c.dtype == bool and c.any()
    h = sole_heights(load_body_model("standin"), res["betas"], res["global_orient"], res["body_pose"], res["transl"])
    assert abs(float(np.median(h[c]))) < 0.01  # planted soles on z = 0
    ground = json.loads((ring3_fit / "summary.json").read_text())["ground"]
    assert ground["contact_runs"] >= 2 and ground["tilt_deg"] is not None
    smoothing = json.loads((ring3_fit / "summary.json").read_text())["smoothing"]
    assert 0 < smoothing["noise_mm"] < 20 and smoothing["moved_mm"] > 0  # the final motion smoothed


def test_outputs_and_static_cameras(ring3_fit):
    stages = sorted(p.name for p in (ring3_fit / "stages").glob("*.npz"))
    assert stages[0] == "0_init.npz" and stages[1] == "1_chunks.npz" and stages[-1].endswith("_final.npz")
    res = load_result(ring3_fit / "result.npz")
    R, t = res["R_w2c"], res["t_w2c"]
    assert (~res["moving"]).all()
    assert np.abs(R - R[:, :1]).max() < 1e-5 and np.abs(t - t[:, :1]).max() < 1e-4  # one pose per static camera
    summary = json.loads((ring3_fit / "summary.json").read_text())
    assert summary["init"]["method"] == "mvg" and summary["rollbacks"] == 0  # 3 static cameras: multi-view geometry
    names = [(r["stage"], r["phase"]) for r in summary["stages"]]
    assert names[:3] == [("chunks", "a"), ("chunks", "b"), ("chunks", "c")]
    # the final phases, then the last one again after each further camera re-solve (resolve.rounds 3)
    assert [p for st, p in names if st == "final"] == ["c", "l", "l", "l"] and names[-1] == ("smooth", "s")
    cams = summary["cameras_resolved"]["cameras"]  # every camera re-solved against the body, in 3 rounds
    assert set(cams) == {"cam1", "cam2", "cam3"} and len(summary["cameras_resolved"]["moves"]) == 3
    for c in cams.values():
        assert c["chosen"] in ("current", "pnp", "kept") and c["residual_px"][1] <= c["residual_px"][0] + 0.5
        assert 0 < c["centre_std_cm"] < 50 and np.isfinite(c["rotation_std_deg"])
    assert all(np.isfinite(r["energy_end"]).all() for r in summary["stages"])
    res_px = summary["residual_px"]  # per camera and keypoint, median pixels
    assert set(res_px) == {"cam1", "cam2", "cam3"} and 0 < res_px["cam1"]["left_knee"] < 30
    resolved = config.load(FitConfig, ring3_fit / "config.yaml")
    assert resolved.chunks.phases[2].iters == 30
    # the world is the ground frame of the first frame: pelvis above the origin, feet on the ground
    assert np.abs(res["joints"][0, 0, :2]).max() < 1e-3
    assert -0.05 < res["keypoints3d"][..., 2][np.isfinite(res["keypoints3d"][..., 2])].min() < 0.1


def test_resume_after_an_interrupted_stage_equals_an_uninterrupted_run(ring3, ring3_fit, tmp_path):
    out = tmp_path / "fit"
    cfg = _fast_cfg(ring3, out)
    events: list[StageEvent] = []
    fit(cfg, on_stage=events.append)
    # one event per stage, in order, named as stage_names says and as the stage files are
    names = stage_names(cfg, 40, 30.0)
    assert names[:2] == ["init", "chunks"] and names[-1] == "final" and len(names) >= 4  # 40 frames: 2 chunks, 1 level
    assert [(e.index, e.name, e.total, e.resumed) for e in events] == [(k, n, len(names), False) for k, n in enumerate(names)]
    assert all(e.seconds >= 0 for e in events)
    assert sorted(p.name for p in (out / "stages").glob("*.npz")) == sorted(f"{k}_{n}.npz" for k, n in enumerate(names))
    # interrupt: the final stage and the result never got written
    final = sorted((out / "stages").glob("*_final.*"))
    for f in final + [out / "result.npz"]:
        f.unlink()
    cfg.resume = True
    events.clear()
    fit(cfg, on_stage=events.append)
    assert [(e.name, e.resumed) for e in events] == [(n, n != "final") for n in names]
    a, b = load_result(ring3_fit / "result.npz"), load_result(out / "result.npz")
    for k in ("joints", "transl", "R_w2c", "t_w2c", "betas"):
        assert np.array_equal(a[k], b[k]), k
    last_kept = sorted((out / "stages").glob("*.state.pt"))[-2].name.split(".")[0]  # the stage before final
    assert json.loads((out / "summary.json").read_text())["resumed_from"] == last_kept
    cfg2 = _fast_cfg(ring3, out, seed=5, resume=True)
    with pytest.raises(InputError, match="seed"):
        fit(cfg2)


def test_bad_input_is_named_before_any_work(ring3, tmp_path, capsys):
    out = tmp_path / "fit"
    rc = main(["fit", str(ring3), "--out", str(out), "--cameras", "cam1,cam9", "--no-progress"])
    assert rc == 2 and "cam9" in capsys.readouterr().err
    rc = main(["fit", str(ring3), "--out", str(out), "--frames", "ten:20"])
    assert rc == 2 and "A:B" in capsys.readouterr().err
    rc = main(["fit", str(tmp_path / "nope"), "--out", str(out)])
    assert rc == 2
    rc = main(["fit", str(ring3), "--out", str(out), "--known-cameras", "--no-progress"])
    assert rc == 2 and "extrinsics" in capsys.readouterr().err
    assert not (out / "result.npz").exists()


def test_a_bad_config_value_fails_as_the_config_loads(tmp_path, capsys):
    """motion_energy (checked by the prior's energy, after initialization, before) fails at load:
    the sequence does not even exist, and the config's error comes first."""
    missing = tmp_path / "no-such-sequence"
    with pytest.raises(InputError, match="motion_energy must be one of .*'mu3'"):
        default_fit_config(str(missing), str(tmp_path / "fit"), motion_energy="mu3")
    rc = main(["fit", str(missing), "--out", str(tmp_path / "fit"), "--set", "motion_energy=mu3", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "motion_energy must be one of" in err and "no-such-sequence" not in err
    assert not (tmp_path / "fit").exists()


def test_cli_fits_a_phones_scene_and_refuses_to_clobber(tmp_path):
    scene = tmp_path / "S"
    assert main(["synth", "--rig", "phones", "--frames", "30", "--out", str(scene)]) == 0
    out = tmp_path / "R"
    fast = config.dump(_fast_cfg(scene, out), tmp_path / "fast.yaml")  # the default schedule, few iterations
    args = ["fit", str(scene), "--out", str(out), "--no-progress", "--config", str(fast)]
    assert main(args) == 0
    res = load_result(out / "result.npz")
    assert res["R_w2c"].shape[:2] == (4, 30) and res["moving"].tolist() == [False, True, False, True]
    assert main(args) == 2  # exists: needs --overwrite


def test_init_places_cameras_from_views_of_a_known_body(tmp_path):
    """Views rendered from the truth itself (perfect estimates) give the true cameras exactly,
    up to the ground-frame convention."""
    from smartmocap.body.model import load_body_model
    from smartmocap.fitting.init import init_from_views
    from smartmocap.geometry.rotations import axis_angle_to_matrix
    from smartmocap.priors import load_default_motion_prior, load_default_pose_prior
    from smartmocap.regressor.estimates import ViewEstimate
    from smartmocap.regressor.evaluate import view_truth

    scene = tmp_path / "scene"
    make_scene(SynthConfig(out=str(scene), rig="rich", frames=30, seed=1))
    gt = np.load(scene / "gt.npz")
    body = load_body_model("standin")
    T = 30
    bp = axis_angle_to_matrix(torch.as_tensor(gt["body_pose"].reshape(T, 21, 3), dtype=torch.float64)).numpy()
    views = []
    for c in range(len(gt["camera_names"])):
        tr = view_truth(gt, c)
        views.append(ViewEstimate(global_orient_c=tr["global_orient_c"], transl_c=tr["transl_c"], body_pose=bp,
                                  betas=np.zeros(10), up_c=tr["up_c"], conf=np.ones(T)))
    init = init_from_views(views, gt["moving"], body, load_default_pose_prior(), load_default_motion_prior())
    # compare camera centres and rotations relative to the first camera (alignment-free)
    R0, R0_t = init.R_w2c[0, 0], gt["R_w2c"][0, 0]
    for c in range(len(views)):
        rel_e = init.R_w2c[c, 5] @ R0.T
        rel_t = gt["R_w2c"][c, 5] @ R0_t.T
        assert np.abs(rel_e - rel_t).max() < 1e-4
    ce = -np.einsum("ctji,ctj->cti", init.R_w2c, init.t_w2c)
    cg = -np.einsum("ctji,ctj->cti", gt["R_w2c"], gt["t_w2c"])
    d_e = np.linalg.norm(ce[:, 5] - ce[0, 5], axis=-1)
    d_t = np.linalg.norm(cg[:, 5] - cg[0, 5], axis=-1)
    assert np.allclose(d_e, d_t, atol=0.02)  # distances between cameras: metric, no scale ambiguity
    assert abs(init.R_w2c[0, 0][:, 2] @ gt["R_w2c"][0, 0][:, 2] - 1) < 1e-4  # same up direction


def test_a_camera_that_never_sees_the_person_is_dropped(tmp_path):
    from smartmocap.io.sequence import load_sequence

    scene = tmp_path / "scene"
    make_scene(SynthConfig(out=str(scene), rig="static-ring", num_cameras=3, frames=25, seed=3))
    for f in sorted((scene / "keypoints" / "cam3").glob("*.json")):  # cam3 detects nobody
        f.write_text(json.dumps({"version": 1.3, "people": []}))
    assert load_sequence(scene).kp2d_obs[2, ..., 2].max() == 0
    out = tmp_path / "fit"
    with pytest.warns(UserWarning, match="cam3"):
        fit(_fast_cfg(scene, out))
    res = load_result(out / "result.npz")
    assert [str(n) for n in res["camera_names"]] == ["cam1", "cam2"]
    assert json.loads((out / "summary.json").read_text())["dropped_cameras"] == ["cam3"]


def test_a_single_moving_camera_fits(tmp_path):
    """No static camera: the body starts on the prior's mean walk; the fit runs and improves the 2D fit."""
    scene = tmp_path / "scene"
    make_scene(SynthConfig(out=str(scene), rig="mono-moving", frames=30, seed=4))
    out = tmp_path / "fit"
    fit(_fast_cfg(scene, out))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["init"]["method"] == "regressor" and summary["init"]["reference_static"] is False
    first = summary["stages"][0]
    assert first["energy_end"][0] < first["energy_start"][0]
    res = load_result(out / "result.npz")
    assert res["moving"].tolist() == [True] and np.isfinite(res["joints"]).all()


def test_refine_focal_moves_a_wrong_focal_length_toward_the_truth(ring3, tmp_path):
    import shutil

    from smartmocap.io.cameras_yaml import read_cameras_yaml, write_cameras_yaml

    scene = tmp_path / "scene"
    shutil.copytree(ring3, scene)
    cfg_cams = read_cameras_yaml(scene / "cameras.yaml")
    f_true = {n: float(c.K[0, 0]) for n, c in cfg_cams.cameras.items()}
    for c in cfg_cams.cameras.values():  # every focal length 12 % too long
        c.K = c.K.copy()
        c.K[0, 0] *= 1.12
        c.K[1, 1] *= 1.12
    (scene / "cameras.yaml").unlink()
    write_cameras_yaml(scene / "cameras.yaml", cfg_cams)
    out = tmp_path / "fit"
    fit(_fast_cfg(scene, out, refine_focal=True))
    res = load_result(out / "result.npz")
    errs = [abs(float(res["K"][c, 0, 0]) / f_true[str(n)] - 1) for c, n in enumerate(res["camera_names"])]
    assert max(errs) < 0.115, errs  # every camera moved from 12 % toward the truth (30 + 30 iterations)
    assert np.allclose(res["K"][:, 0, 0] / res["K"][:, 1, 1], 1.0)  # fx and fy scaled together


def test_sixty_fps_keypoints_are_fitted_with_the_prior_at_thirty(tmp_path):
    from smartmocap.fitting.problem import resample_to_prior_rate

    j = torch.arange(9.0).reshape(1, 9, 1, 1).expand(1, 9, 1, 3)
    R = torch.eye(3).expand(1, 9, 1, 3, 3)
    j30, R30 = resample_to_prior_rate(j, R, 2.0)  # 60 -> 30 fps: every other frame
    assert j30[0, :, 0, 0].tolist() == [0.0, 2.0, 4.0, 6.0, 8.0] and R30.shape == (1, 5, 1, 3, 3)
    j25, _ = resample_to_prior_rate(j, R, 25 / 30)  # 25 -> 30 fps: interpolated
    assert torch.allclose(j25[0, :4, 0, 0], torch.tensor([0.0, 5 / 6, 10 / 6, 15 / 6]))
    from smartmocap.fitting.fit import prior_rows

    assert prior_rows(60, 1.0) is None  # 30 fps input: the rows are the input frames
    assert torch.allclose(prior_rows(6, 25 / 30), torch.arange(7, dtype=torch.float64) * 25 / 30)  # 0.2 s: 7 rows at 30 fps
    assert prior_rows(7, 2.0).tolist() == [0.0, 2.0, 4.0, 6.0]
    scene = tmp_path / "scene"
    make_scene(SynthConfig(out=str(scene), rig="static-ring", num_cameras=3, frames=60, fps=60.0, seed=6))
    out = tmp_path / "fit"
    fit(_fast_cfg(scene, out, output_rows="prior"))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fps"] == 60.0 and summary["prior_frame_step"] == 2.0
    assert any("motion" in r["terms_end"] for r in summary["stages"])  # 60 frames = 30 prior frames: one window
    full = load_result(sorted((out / "stages").glob("*_final.npz"))[0])
    assert len(full["frame_ids"]) == 60  # stage files: one row per input frame
    e = world_errors(full, np.load(scene / "gt.npz"))
    assert e["w_mpjpe_cm"] < 10.0, e
    res = load_result(out / "result.npz")  # output_rows=prior: the 30 fps grid, every other input frame
    assert res["fps"] == 30.0 and len(res["frame_ids"]) == 30 and summary["output_rows"]["rows"] == 30
    assert np.array_equal(res["input_frame"], full["frame_ids"][::2].astype(np.float32))
    assert np.allclose(res["joints"], full["joints"][::2], atol=1e-5)
    assert np.allclose(res["R_w2c"], full["R_w2c"][:, ::2], atol=1e-5)
    assert np.array_equal(res["kp2d_obs"], full["kp2d_obs"][:, ::2], equal_nan=True)


def test_shipped_fit_configs_load_and_name_their_phases():
    root = Path(__file__).resolve().parent.parent
    default = config.load(FitConfig, root / "configs" / "fit" / "default.yaml")  # the link to the packaged file
    default.validate()
    assert [p.name for p in default.chunks.phases] == ["a", "b", "c"]
    assert default.chunks.phases[0].free == ["cameras"] and not default.chunks.phases[2].anchor_first_root  # issue 19
    assert [p.optimizer for p in default.final.phases] == ["adam", "lbfgs"]
    authors = config.load(FitConfig, root / "configs" / "fit" / "authors.yaml")
    authors.validate()
    assert [p.iters for p in authors.chunks.phases] == [2000, 1000, 1000] and authors.final.phases[0].iters == 2000
    assert (authors.motion_energy, authors.robust, authors.stitch_len) == ("mu2", "l2", 2)
    assert authors.chunks.phases[2].weights.w_joint_smooth == 0.5 and authors.chunks.phases[0].weights.w_betas == 100.0
    with pytest.raises(InputError, match="unknown variable group"):
        default.chunks.phases[0].free = ["cameras", "elbows"]
        default.validate()


def test_mvg_hold_keeps_static_cameras_through_a_phase():
    from smartmocap.fitting.config import PhaseConfig
    from smartmocap.fitting.stages import run_phase

    class Toy(torch.nn.Module):  # a stand-in problem: energy = squared distance of every camera parameter to 1
        def __init__(self):
            super().__init__()
            self.rig = torch.nn.Module()
            for name, shape in (("rot6d_static", (1, 2, 6)), ("center_static", (1, 2, 3)), ("rot6d_moving", (1, 1, 4, 6)),
                                ("center_moving", (1, 1, 4, 3))):
                setattr(self.rig, name, torch.nn.Parameter(torch.zeros(shape)))

        def groups(self):
            r = self.rig
            return {"cameras": [r.rot6d_static, r.rot6d_moving, r.center_static, r.center_moving], "focal": [],
                    "root": [], "pose": [], "betas": []}

        def energy(self, data, ctx, weights):
            e = sum(((p - 1) ** 2).sum() for p in self.groups()["cameras"])
            return e[None], {"toy": e[None]}

    for hold, frozen in (("none", ()), ("rotations", ("rot6d_static",)), ("poses", ("rot6d_static", "center_static"))):
        toy = Toy()
        ph = PhaseConfig(name="a", free=["cameras"], iters=20, lr_cameras=0.05)
        run_phase(toy, None, None, ph, hold_static=hold)
        for name in ("rot6d_static", "center_static", "rot6d_moving", "center_moving"):
            moved = bool(getattr(toy.rig, name).abs().max() > 0)
            assert moved == (name not in frozen), (hold, name)


def test_mvg_agreement_takes_the_median_camera():
    from scipy.spatial.transform import Rotation

    from smartmocap.fitting.init import MVG_AGREEMENT_DEG, mvg_agrees_with_views
    from smartmocap.regressor.estimates import ViewEstimate

    T, C = 6, 4
    R_body_w = Rotation.from_rotvec([0.0, 0.0, 0.4]).as_matrix()
    R_w2c = np.stack([Rotation.from_rotvec([0.3 * c, 1.0, 0.1 * c]).as_matrix() for c in range(C)])

    def views(offsets_deg):
        out = []
        for c in range(C):
            off = Rotation.from_rotvec([0.0, np.radians(offsets_deg[c]), 0.0]).as_matrix()
            go = np.broadcast_to(off @ R_w2c[c] @ R_body_w, (T, 3, 3)).astype(np.float32)
            out.append(ViewEstimate(global_orient_c=go, transl_c=np.zeros((T, 3), np.float32),
                                    body_pose=np.zeros((T, 21, 3), np.float32), betas=np.zeros(10, np.float32),
                                    up_c=np.zeros((T, 3), np.float32), conf=np.ones(T, np.float32), source="test"))
        return out

    geometry = np.broadcast_to(R_w2c[:, None], (C, T, 3, 3))
    moving = np.zeros(C, bool)
    ok, angle = mvg_agrees_with_views(views([0, 0, 0, 0]), geometry, moving)
    assert ok and angle < 1e-3
    ok, angle = mvg_agrees_with_views(views([0, 40, 0, 0]), geometry, moving)  # one bad view: the median keeps it
    assert ok and angle < 1e-3
    ok, angle = mvg_agrees_with_views(views([0, 40, -40, 40]), geometry, moving)  # most views disagree
    assert not ok and angle > MVG_AGREEMENT_DEG


def test_a_thin_mvg_structure_falls_back_to_the_views(ring3, ring3_fit, tmp_path):
    """``init.mvg_min_spread_m``: the geometry's point cloud spread (summary.json
    ``mvg_structure_std_m``, metres, largest first) below it hands the cameras to the regressor."""
    spread = json.loads((ring3_fit / "summary.json").read_text())["init"]["mvg_structure_std_m"]
    assert len(spread) == 3 and spread[0] >= spread[1] >= spread[2] > 0.05  # a walk: metres of structure
    cfg = _fast_cfg(ring3, tmp_path / "fit")
    for stage in (cfg.chunks, cfg.stitched, cfg.final):
        for ph in stage.phases:
            ph.iters = 1
    cfg.init.mvg_min_spread_m = spread[1] + 0.01
    fit(cfg)
    method = json.loads((tmp_path / "fit" / "summary.json").read_text())["init"]["method"]
    assert method == f"regressor (mvg structure spreads {spread[1]:.2f} m < init.mvg_min_spread_m)"
    cfg.init.mvg_min_spread_m = -1.0
    with pytest.raises(InputError, match="init.mvg_min_spread_m must be >= 0"):
        cfg.validate()


def test_cameras_started_apart_are_synchronized_by_the_fit(tmp_path):
    """A camera started 0.4 s after the first and one at 60 fps: the fit finds the offset from the
    keypoints, reports it and writes it to the result."""
    scene = tmp_path / "scene"
    make_scene(SynthConfig(out=str(scene), rig="static-ring", num_cameras=3, frames=240, seed=4,
                           time_offsets_s=[0.0, 0.4, -0.3], camera_fps=[30.0, 30.0, 60.0]))
    out = tmp_path / "fit"
    fit(_fast_cfg(scene, out))
    res = load_result(out / "result.npz")
    err = (np.asarray(res["time_offset_s"]) - [0.0, 0.4, -0.3]) * 30.0
    assert np.abs(err).max() < 1.0, err
    np.testing.assert_allclose(res["camera_fps"], [30, 30, 60])
    assert len(res["frame_ids"]) == 240  # the first camera's frames
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sync"]["mode"] == "auto" and set(summary["sync"]["estimates"]) == {"cam2", "cam3"}
    assert set(summary["sync_refined"]["moved_frames"]) == {"cam2", "cam3"}
    from smartmocap.cli.fit_cmd import clock_lines

    line = clock_lines(out / "summary.json")[0]
    assert line.startswith("camera clocks (auto): cam1 +0.0000 s") and "cam2 +0.4" in line and "estimated" in line


def test_a_guessed_focal_length_is_refined_by_default(ring3, tmp_path):
    import shutil

    import yaml

    scene = tmp_path / "scene"
    shutil.copytree(ring3, scene)
    data = yaml.safe_load((scene / "cameras.yaml").read_text())
    f_true = {n: float(c["K"][0][0]) for n, c in data["cameras"].items()}
    for c in data["cameras"].values():
        c["K"] = "auto"
    (scene / "cameras.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "fit"
    fit(_fast_cfg(scene, out))
    res = load_result(out / "result.npz")
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["focal_px"]) == set(f_true)
    for c, n in enumerate(res["camera_names"]):
        guess, found = summary["focal_px"][n]["guess"], float(res["K"][c, 0, 0])
        assert found == pytest.approx(summary["focal_px"][n]["found"], abs=0.01)
        assert found != pytest.approx(guess, rel=1e-4)  # refined, not kept
    off = summary["focal_px"]
    assert all(abs(off[n]["guess"] / f_true[n] - 1) > 0.05 for n in f_true)  # the guess is off


_FIT_IN_A_PROCESS = """
import sys, torch
from smartmocap.fitting.config import default_fit_config
from smartmocap.fitting.fit import fit
torch.set_num_threads(1)
cfg = default_fit_config(sys.argv[1], sys.argv[2], progress=False)
for stage, iters in (("chunks", (15, 15, 30)), ("stitched", (15,)), ("final", (30, 2)), ("smooth", (3,))):
    for ph, n in zip(getattr(cfg, stage).phases, iters):
        ph.iters = n
fit(cfg)
"""


def test_a_fit_does_not_depend_on_the_process_hash_seed(ring3, tmp_path):
    """The same fit in two processes whose string hashes differ (PYTHONHASHSEED 1 and 3 iterate
    {"root", "pose"} in opposite orders) gives bit-identical results: the optimizers' parameters
    come in one fixed order (a set's order once made every run's L-BFGS round differently)."""
    import os
    import subprocess
    import sys

    outs = []
    for seed in ("1", "3"):
        out = tmp_path / f"fit_{seed}"
        env = {**os.environ, "PYTHONHASHSEED": seed, "OMP_NUM_THREADS": "1"}
        subprocess.run([sys.executable, "-c", _FIT_IN_A_PROCESS, str(ring3), str(out)], env=env, check=True,
                       capture_output=True)
        outs.append(load_result(out / "result.npz"))
    for k in ("joints", "transl", "global_orient", "body_pose", "R_w2c", "t_w2c", "betas"):
        assert np.array_equal(outs[0][k], outs[1][k]), k
