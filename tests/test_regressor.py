"""The keypoint-to-body regressor: layout, input normalization, network, training views, training
loop, inference, regress.npz and the `regress` / `train-regressor` commands."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from smartmocap import config
from smartmocap.body.model import load_body_model
from smartmocap.cli.main import main
from smartmocap.errors import InputError
from smartmocap.geometry.cameras import intrinsics, look_at, project
from smartmocap.geometry.rotations import axis_angle_to_matrix
from smartmocap.io.formats import FORMATS
from smartmocap.regressor.estimates import ViewEstimate, empty_view, load_regress, save_regress
from smartmocap.regressor.layout import FORMAT_MASKS, NUM_POINTS, UNION_NAMES, to_union, union_index
from smartmocap.regressor.model import BodyRegressor, RegressorNetConfig
from smartmocap.regressor.normalize import fill_nearest, normalize_keypoints, pixels_to_normalized
from smartmocap.regressor.synthesis import ParamWindowDataset, ViewSamplerConfig, render_views, union_regressor
from smartmocap.regressor.task import LossWeights, RegressorTask, RenderedViews
from smartmocap.regressor.train import RegressorTrainConfig, load_config, train_regressor
from smartmocap.train.checkpoint import load_checkpoint
from smartmocap.train.loop import LoopConfig

CONFIGS = Path(__file__).resolve().parent.parent / "configs" / "regressor"


@pytest.fixture(scope="module")
def body():
    return load_body_model("standin")


def _write_clips(folder: Path, n: int, frames: int = 80, seed: int = 0) -> list[Path]:
    """Small AMASS-layout clips: a walk forward along +X with swinging joints."""
    folder.mkdir(parents=True, exist_ok=True)
    g = np.random.default_rng(seed)
    paths = []
    for i in range(n):
        t = np.linspace(0, frames / 30, frames)[:, None]
        poses = np.zeros((frames, 72), np.float32)
        poses[:, 3:66] = 0.25 * np.sin(t * (1 + g.random((1, 63)) * 3) + g.random((1, 63)) * 6)
        poses[:, 0] = math.pi / 2  # the Y-up body stood up in the Z-up world
        trans = np.concatenate([t * 0.8, 0 * t, 0.95 + 0 * t], 1).astype(np.float32)
        p = folder / f"clip{i}.npz"
        np.savez(p, poses=poses, trans=trans, betas=np.zeros(10, np.float32), gender="neutral", mocap_framerate=30.0)
        paths.append(p)
    return paths


# ---- layout and normalization ---------------------------------------------------------------

def test_union_layout_holds_every_format():
    assert NUM_POINTS == 28 and len(set(UNION_NAMES)) == 28
    for r, (name, fmt) in enumerate(FORMATS.items()):
        idx = union_index(name)
        assert [UNION_NAMES[i] for i in idx] == list(fmt.names)
        assert FORMAT_MASKS[r].sum() == fmt.num_keypoints
    kp = torch.arange(17 * 3, dtype=torch.float32).reshape(17, 3) + 1
    u = to_union(kp, "COCO_17")
    assert torch.equal(u[UNION_NAMES.index("left_hip")], kp[FORMATS["COCO_17"].index("left_hip")])
    assert float(u[UNION_NAMES.index("neck")].abs().sum()) == 0.0  # COCO has no neck: masked
    with pytest.raises(ValueError, match="expected 25"):
        to_union(kp, "BODY_25")


def test_pixels_to_normalized_inverts_the_intrinsics():
    K = intrinsics(1200.0, 1100.0, 950.0, 530.0, dtype=torch.float64)
    xy = torch.tensor([[0.1, -0.2], [0.0, 0.0], [-0.3, 0.25]], dtype=torch.float64)
    uv = xy * torch.tensor([1200.0, 1100.0], dtype=torch.float64) + torch.tensor([950.0, 530.0], dtype=torch.float64)
    assert torch.allclose(pixels_to_normalized(uv, K), xy, atol=1e-12)


def test_input_is_the_same_through_two_lenses(body):
    """A body projected through two different intrinsics gives the same network input after K^-1."""
    reg = union_regressor(body)
    T = 5
    go = torch.tensor([math.pi / 2, 0.0, 0.0]).expand(T, 3)
    R_go = axis_angle_to_matrix(go)
    bp = torch.eye(3).expand(T, 21, 3, 3)
    tr = torch.tensor([[0.1 * t, 0.0, 0.95] for t in range(T)])
    joints, points = body.joints_and_points(torch.zeros(10), R_go, bp, tr, reg.vertex_ids)
    kp3d = reg(joints, points).double()  # (T, 28, 3)
    R, t = look_at(torch.tensor([0.5, -5.0, 1.5], dtype=torch.float64), torch.tensor([0.3, 0.0, 1.0], dtype=torch.float64))
    inputs = []
    for K in (intrinsics(1000.0, 1000.0, 960.0, 540.0, dtype=torch.float64),
              intrinsics(1700.0, 1650.0, 610.0, 380.0, dtype=torch.float64)):
        uv, _ = project(kp3d, R, t, K)
        kp2d = torch.cat([uv, torch.full(uv.shape[:-1] + (1,), 0.9, dtype=uv.dtype)], -1)
        inputs.append(normalize_keypoints(kp2d[None], K[None]))
    (p1, b1, ok1), (p2, b2, ok2) = inputs
    assert ok1.all() and ok2.all()
    assert torch.allclose(p1, p2, atol=1e-9) and torch.allclose(b1, b2, atol=1e-9)
    # the box keeps the depth: a body twice as far has a box half the size
    assert float(p1[..., 2].min()) == pytest.approx(0.9)


def test_frames_without_detection_are_masked_and_take_the_nearest_box():
    T = 6
    kp = torch.zeros(1, T, NUM_POINTS, 3)
    g = torch.Generator().manual_seed(0)
    for t in (1, 4):
        kp[0, t, :10, :2] = 500 + 100 * torch.rand(10, 2, generator=g) + 30 * t
        kp[0, t, :10, 2] = 0.8
    kp[0, 2, :2, 2] = 1.0  # two points only: not a detection
    K = intrinsics(1000.0, 1000.0, 500.0, 500.0)[None]
    points, box, ok = normalize_keypoints(kp, K)
    assert ok[0].tolist() == [False, True, False, False, True, False]
    assert float(points[0, 2].abs().sum()) == 0.0
    for t, src in ((0, 1), (2, 1), (3, 4), (5, 4)):
        assert torch.equal(box[0, t], box[0, src])
    vals = torch.arange(5.0)[None, :, None]
    filled = fill_nearest(vals, torch.tensor([[False, True, False, False, True]]))
    assert filled[0, :, 0].tolist() == [1.0, 1.0, 1.0, 4.0, 4.0]


# ---- network ----------------------------------------------------------------------------------

def test_network_is_temporal_with_a_finite_receptive_field():
    cfg = RegressorNetConfig(width=32, blocks=3, kernel=3, dropout=0.0)
    rf = cfg.receptive_field()
    assert rf == 1 + 2 * (1 + 2 + 4)
    torch.manual_seed(0)
    net = BodyRegressor(cfg).eval()
    T = 40
    g = torch.Generator().manual_seed(1)
    pts, box = torch.randn(1, T, NUM_POINTS, 3, generator=g), torch.randn(1, T, 3, generator=g)
    ok = torch.ones(1, T, dtype=torch.bool)
    a = net(pts, box, ok)["pose6d"]
    pts2 = pts.clone()
    pts2[0, 0] += 1.0  # frame 0 changes
    b = net(pts2, box, ok)["pose6d"]
    half = rf // 2
    assert not torch.allclose(a[0, :half], b[0, :half])
    assert torch.allclose(a[0, half + 1:], b[0, half + 1:], atol=1e-6)


def test_decode_recovers_a_known_pelvis():
    box = torch.tensor([[[0.1, -0.05, math.log(0.4)]]])  # centre, log scale
    raw = {"pose6d": torch.tensor([1.0, 0, 0, 1, 0, 0]).expand(1, 1, 21, 6), "root6d": torch.tensor([[[1.0, 0, 0, 1, 0, 0]]]),
           "root_offset": torch.tensor([[[0.25, 0.5]]]), "log_zs": torch.tensor([[math.log(1.6)]]),
           "up": torch.tensor([[[0.0, -2.0, 0.0]]]), "betas": torch.zeros(1, 10)}
    d = BodyRegressor.decode(raw, box)
    z = 1.6 / 0.4
    xy = (0.1 + 0.4 * 0.25, -0.05 + 0.4 * 0.5)
    assert torch.allclose(d["transl_c"][0, 0], torch.tensor([xy[0] * z, xy[1] * z, z]))
    assert torch.allclose(d["up_c"][0, 0], torch.tensor([0.0, -1.0, 0.0]))
    assert torch.allclose(d["global_orient_c"][0, 0], torch.eye(3))


# ---- training views ---------------------------------------------------------------------------

def test_rendered_views_are_consistent(tmp_path, body):
    paths = _write_clips(tmp_path / "clips", 2)
    ds = ParamWindowDataset(paths, window=32, windows_per_clip=3, generator=torch.Generator().manual_seed(0))
    assert len(ds) == 6 and ds[0]["body_pose"].shape == (32, 21, 3)
    batch = torch.utils.data.default_collate([ds[i] for i in range(6)])
    cfg = ViewSamplerConfig(noise_px=[1e-6, 1e-6], drop=[0.0, 0.0], outliers=[0.0, 0.0], placement_cm=0.0,
                            hip_raise_cm=[0.0, 0.0], hip_widen_cm=[0.0, 0.0])
    v = render_views(batch, body, union_regressor(body), cfg, np.random.default_rng(3))
    assert v["points"].shape == (6, 32, NUM_POINTS, 3) and v["betas"].shape == (6, 10)
    # noiseless detections are the projections of the truth's camera-frame keypoints
    xy = v["kp3d_c"][..., :2] / v["kp3d_c"][..., 2:]
    det = v["kp2d_obs"][..., 2] > 0
    uv = xy * v["K"][:, None, None, [0, 1], [0, 1]] + v["K"][:, None, None, [0, 1], [2, 2]]
    assert det.any() and torch.allclose(uv[det], v["kp2d_obs"][..., :2][det], atol=1e-2)
    # up is the world's +Z in the camera frame; the pelvis is where the joints put it
    assert torch.allclose(v["up_c"], v["R_w2c"][..., :, 2])
    assert torch.allclose(v["transl_c"], v["joints_c"][:, :, 0])
    # the same generator seed gives the same views
    w = render_views(batch, body, union_regressor(body), cfg, np.random.default_rng(3))
    assert torch.equal(v["kp2d_obs"], w["kp2d_obs"])


def test_limb_and_neck_placement_moves_points_together(tmp_path, body):
    """``chain_offset_cm`` moves each limb's points by one shared, side-mirrored offset (in their
    anchor frames) and ``neck_shift_cm`` the neck along the chest's up axis; off (the defaults) the
    views are those of the earlier weights, bit for bit."""
    paths = _write_clips(tmp_path / "clips", 1)
    ds = ParamWindowDataset(paths, window=8, windows_per_clip=4, generator=torch.Generator().manual_seed(0))
    batch = torch.utils.data.default_collate([ds[i] for i in range(4)])
    common = dict(noise_px=[1e-6, 1e-6], drop=[0.0, 0.0], outliers=[0.0, 0.0], placement_cm=0.0,
                  hip_raise_cm=[0.0, 0.0], hip_widen_cm=[0.0, 0.0], edge_prob=0.0, off_centre=0.0,
                  distance_m=[4.0, 4.0], body_px_fraction=[0.5, 0.5])
    reg = union_regressor(body)
    base = render_views(batch, body, reg, ViewSamplerConfig(**common), np.random.default_rng(3))
    same = render_views(batch, body, reg, ViewSamplerConfig(chain_offset_cm=0.0, neck_shift_cm=[0.0, 0.0], **common),
                        np.random.default_rng(3))
    assert torch.equal(base["kp2d_obs"], same["kp2d_obs"])
    with pytest.raises(ValueError, match="neck_shift_cm"):
        ViewSamplerConfig(neck_shift_cm=[5.0, -5.0]).validate()
    with pytest.raises(ValueError, match="chain_offset_cm"):
        ViewSamplerConfig(chain_offset_cm=-1.0).validate()

    # the detector's world points, as render_views hands them to detect_points
    from smartmocap.regressor import synthesis
    captured = {}
    real_detect = synthesis.detect_points

    def spy(kp_w, cams, cfg, rng, fmt_mask=None):
        captured["kp_w"] = kp_w.clone()
        return real_detect(kp_w, cams, cfg, rng, fmt_mask)
    synthesis.detect_points = spy
    try:
        pts = []
        for cfg in (ViewSamplerConfig(**common), ViewSamplerConfig(chain_offset_cm=5.0, **common),
                    ViewSamplerConfig(neck_shift_cm=[-8.0, -8.0], **common)):
            render_views(batch, body, reg, cfg, np.random.default_rng(3))
            pts.append(captured["kp_w"])
        p0, p1, p2 = pts
    finally:
        synthesis.detect_points = real_detect
    d = (p1 - p0).norm(dim=-1)  # (B, T, 28)
    moved = {n for k, n in enumerate(UNION_NAMES) if d[..., k].max() > 1e-6}
    assert moved == {f"{s}_{p}" for s in ("left", "right") for p in ("shoulder", "elbow", "wrist", "knee", "ankle")}
    # one offset per limb: equal lengths along the arm, mirrored sides have equal lengths too
    arm = [UNION_NAMES.index(f"left_{p}") for p in ("shoulder", "elbow", "wrist")]
    assert torch.allclose(d[..., arm[0]], d[..., arm[1]], atol=1e-6) and torch.allclose(d[..., arm[0]], d[..., arm[2]], atol=1e-6)
    r = UNION_NAMES.index("right_knee")
    assert torch.allclose(d[..., UNION_NAMES.index("left_knee")], d[..., r], atol=1e-6)
    # the neck 8 cm down the chest, nothing else moved
    d2 = (p2 - p0).norm(dim=-1)
    neck = UNION_NAMES.index("neck")
    assert torch.allclose(d2[..., neck], torch.full_like(d2[..., neck], 0.08), atol=1e-6)
    assert float(d2[..., [k for k in range(NUM_POINTS) if k != neck]].max()) < 1e-9
    assert float((p2 - p0)[..., neck, 2].max()) < 0  # down: the test bodies stand upright


def test_real_noise_views(tmp_path, body):
    """``real_noise: 1`` gives every view synth's real-detector noise (errors in proportion to the
    body's image size, gross errors on the limbs); 0 leaves the gaussian views bit for bit."""
    paths = _write_clips(tmp_path / "clips", 2)
    ds = ParamWindowDataset(paths, window=32, windows_per_clip=3, generator=torch.Generator().manual_seed(0))
    batch = torch.utils.data.default_collate([ds[i] for i in range(6)])
    common = dict(drop=[0.0, 0.0], outliers=[0.0, 0.0], placement_cm=0.0, hip_raise_cm=[0.0, 0.0], hip_widen_cm=[0.0, 0.0])
    views = {}
    for name, cfg in (("clean", ViewSamplerConfig(noise_px=[1e-6, 1e-6], **common)),
                      ("clean_0", ViewSamplerConfig(noise_px=[1e-6, 1e-6], real_noise=0.0, **common)),
                      ("real", ViewSamplerConfig(noise_px=[1e-6, 1e-6], real_noise=1.0, **common))):
        views[name] = render_views(batch, body, union_regressor(body), cfg, np.random.default_rng(3))
    assert torch.equal(views["clean"]["kp2d_obs"], views["clean_0"]["kp2d_obs"])
    v = views["real"]
    xy = v["kp3d_c"][..., :2] / v["kp3d_c"][..., 2:]
    uv = xy * v["K"][:, None, None, [0, 1], [0, 1]] + v["K"][:, None, None, [0, 1], [2, 2]]
    det = v["kp2d_obs"][..., 2] > 0
    err = (uv - v["kp2d_obs"][..., :2]).norm(dim=-1)  # (B, T, K)
    ys = torch.where(det, v["kp2d_obs"][..., 1], torch.nan)
    height = (ys.nan_to_num(-1e9).amax(-1) - ys.nan_to_num(1e9).amin(-1))[..., None].expand_as(err)  # (B, T, K)
    rel = (err / height)[det]
    assert 0.01 < rel.median() < 0.04  # ~2.2 % of the body's height (the measured median)
    wrist = [k for k, n in enumerate(UNION_NAMES) if "wrist" in n]
    face = [k for k, n in enumerate(UNION_NAMES) if n in ("nose", "left_eye", "right_eye")]
    gross = err / height > 0.087  # 4x the median
    assert gross[..., wrist][det[..., wrist]].float().mean() > 0.15  # the limbs' gross errors
    assert gross[..., face][det[..., face]].float().mean() < 0.02  # none on the face
    with pytest.raises(ValueError, match="real_noise"):
        ViewSamplerConfig(real_noise=1.5).validate()


def test_sampled_cameras_cover_the_ranges(body):
    from smartmocap.regressor.synthesis import sample_cameras

    B, T = 400, 4
    pelvis = np.zeros((B, T, 3))
    pelvis[..., 2] = 0.95
    cfg = ViewSamplerConfig()
    cams = sample_cameras(pelvis, cfg, np.random.default_rng(0))
    centers = -np.einsum("btji,btj->bti", cams["R_w2c"], cams["t_w2c"])[:, 0]
    d = np.linalg.norm(centers[:, :2], axis=-1)
    static = ~cams["moving"]
    assert 1.4 < d[static].min() < 2.5 and 14.0 < d[static].max() <= 20.01
    assert centers[static, 2].min() >= 0.29 and centers[static, 2].max() > 8.0
    assert 0.3 < cams["moving"].mean() < 0.7
    f_over_w = cams["K"][:, 0, 0] / cams["image_size"][:, 0]
    assert f_over_w.min() > 0.05 and f_over_w.max() < 40
    # roll within +-10 deg: seen from cameras that look about level, the image's up stays within
    # ~10 deg (plus the aiming offset's share) of the world's
    up_c = cams["R_w2c"][:, 0, :, 2]  # (B, 3)
    level = static & (np.abs(up_c[:, 2]) < 0.3)
    tilt = np.degrees(np.arctan2(up_c[level, 0], -up_c[level, 1]))
    assert level.sum() > 50 and 7.0 < np.abs(tilt).max() < 16.0


# ---- training ---------------------------------------------------------------------------------

def _tiny_cfg(tmp_path, **kw) -> RegressorTrainConfig:
    base = dict(out=str(tmp_path / "run"), net=RegressorNetConfig(width=48, blocks=2, kernel=3, dropout=0.0),
                window=16, batch_size=8, epochs=1, lr=3e-3, warmup_steps=0, lr_schedule="constant",
                log_every=10, val_every=1, progress=False, num_threads=1, export_dtype="float32")
    base.update(kw)
    return RegressorTrainConfig(**base)


def test_a_tiny_model_overfits_a_handful_of_windows(tmp_path, body):
    paths = _write_clips(tmp_path / "clips", 2, frames=40)
    windows = ParamWindowDataset(paths, window=16, windows_per_clip=4, generator=torch.Generator().manual_seed(0))
    views = ViewSamplerConfig(noise_px=[0.5, 0.5], drop=[0.0, 0.0], outliers=[0.0, 0.0])
    fixed = RenderedViews(windows, body, views, seed=0)  # the same 8 views every step

    class Repeat(torch.utils.data.Dataset):
        def __len__(self):
            return 8 * 300

        def __getitem__(self, i):
            return fixed[i % 8]

    cfg = _tiny_cfg(tmp_path, epochs=1)
    task = RegressorTask(cfg.net, views, LossWeights(), body)
    run = train_regressor(cfg, task_and_data=(task, Repeat(), fixed))
    rows = (run / "log.csv").read_text().splitlines()
    assert len(rows) == 2
    torch.manual_seed(0)
    first = task.loss(BodyRegressor(cfg.net), torch.utils.data.default_collate([fixed[i] for i in range(8)]),
                      torch.device("cpu"), None, 0.0)[0].item()
    model = BodyRegressor.from_model_config(load_checkpoint(run / "last.pt")["model_config"])
    model.load_state_dict(load_checkpoint(run / "last.pt")["model_state"])
    model.eval()
    last = task.loss(model, torch.utils.data.default_collate([fixed[i] for i in range(8)]),
                     torch.device("cpu"), None, 0.0)[0].item()
    assert last < first / 10, (first, last)
    assert (run / "weights.pt").is_file() and (run / "config.yaml").is_file() and (run / "loss.png").is_file()


def test_the_loop_takes_its_settings_from_the_training_configs():
    from dataclasses import fields

    from smartmocap.priors.train_config import TrainConfig

    for cls in (RegressorTrainConfig, TrainConfig):
        assert issubclass(cls, LoopConfig)
        assert {f.name for f in fields(LoopConfig)} <= {f.name for f in fields(cls)}
        docs = config.field_docs(cls)
        assert all(docs[f.name] for f in fields(LoopConfig))  # inherited docs of redeclared fields
    reg, prior = RegressorTrainConfig(), TrainConfig()
    assert (reg.epochs, reg.export_dtype, reg.out, prior.epochs, prior.out) == (20, "float16", "runs/regressor",
                                                                                100, "runs/prior")


def test_shipped_config_loads_and_bad_values_are_named(tmp_path):
    cfg = load_config(CONFIGS / "cpu.yaml")
    assert cfg.val_pool == ["dataset-1_*"] and cfg.test_clips == ["dataset-2_*_00[123]"]
    assert cfg.net.receptive_field() >= 25
    p = tmp_path / "c.yaml"
    p.write_text("net:\n  kernel: 4\n")
    with pytest.raises(InputError, match="kernel"):
        load_config(p)
    p.write_text("views:\n  distance_m: [20, 1.5]\n")
    with pytest.raises(InputError, match="distance_m"):
        load_config(p)
    p.write_text("views:\n  distanc_m: [1, 2]\n")
    with pytest.raises(InputError, match="distanc_m"):
        load_config(p)


def test_cli_trains_resumes_and_refuses_to_clobber(tmp_path):
    _write_clips(tmp_path / "clips", 6, frames=40)
    out = tmp_path / "run"
    args = ["train-regressor", "--config", str(CONFIGS / "cpu.yaml"), "--data", str(tmp_path / "clips"),
            "--out", str(out), "--max-steps", "2", "--batch-size", "4", "--no-progress",
            "--set", "net.width=32", "--set", "net.blocks=2", "--set", "window=16", "--set", "log_every=1",
            "--set", "val_pool=['*']", "--set", "test_clips=[]", "--set", "num_threads=1"]
    assert main(args) == 0
    resolved = load_config(out / "config.yaml")
    assert (resolved.net.width, resolved.window, resolved.batch_size) == (32, 16, 4)
    assert main(args) == 2  # the run exists
    assert main(["train-regressor", "--resume", str(out / "last.pt"), "--max-steps", "3", "--no-progress"]) == 0
    log = (out / "log.csv").read_text().splitlines()
    assert log[-1].split(",")[1] == "3"


# ---- estimates, inference, regress ----------------------------------------------------------

def _view(T: int, seed: int) -> ViewEstimate:
    g = np.random.default_rng(seed)
    R = np.linalg.qr(g.normal(size=(T, 3, 3)))[0].astype(np.float32)
    up = g.normal(size=(T, 3)).astype(np.float32)
    return ViewEstimate(global_orient_c=R, transl_c=g.normal(size=(T, 3)).astype(np.float32),
                        body_pose=np.repeat(R[:, None], 21, 1), betas=g.normal(size=10).astype(np.float32),
                        up_c=up / np.linalg.norm(up, axis=-1, keepdims=True), conf=np.ones(T, np.float32))


def test_regress_npz_round_trip_and_no_clobber(tmp_path):
    views = [_view(7, 0), empty_view(7)]
    p = save_regress(tmp_path / "regress.npz", ["a", "b"], np.arange(7) + 3, views)
    names, fids, back = load_regress(p)
    assert names == ["a", "b"] and fids.tolist() == list(range(3, 10))
    assert np.array_equal(back[0].transl_c, views[0].transl_c) and np.isnan(back[1].transl_c).all()
    assert back[1].conf.sum() == 0 and back[0].source == "regressor"
    with pytest.raises(InputError, match="already exists"):
        save_regress(p, ["a", "b"], np.arange(7), views)
    with pytest.raises(ValueError, match="transl_c"):
        bad = _view(7, 1)
        bad.transl_c = bad.transl_c[:, :2]
        save_regress(tmp_path / "r2.npz", ["a"], np.arange(7), [bad])


def _scene(tmp_path, rig="phones", frames=45, seed=0, **kw) -> Path:
    from smartmocap.synth.scene import SynthConfig, make_scene

    out = tmp_path / f"scene_{rig}_{seed}"
    make_scene(SynthConfig(out=str(out), rig=rig, frames=frames, seed=seed, **kw))
    return out


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = (a * b).sum(-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def test_regress_command_writes_its_outputs(tmp_path):
    scene = _scene(tmp_path, "phones", frames=30)
    out = tmp_path / "reg"
    assert main(["regress", str(scene), "--out", str(out)]) == 0
    names, fids, views = load_regress(out / "regress.npz")
    gt = np.load(scene / "gt.npz")
    assert names == [str(n) for n in gt["camera_names"]] and fids.tolist() == gt["frame_ids"].tolist()
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["cameras"]) == set(names) and all(d["source"] == "regressor" for d in summary["cameras"].values())
    assert (out / "regress_config.yaml").is_file()
    for v in views:
        ok = v.conf > 0
        assert ok.mean() > 0.5
        assert np.isnan(v.transl_c[~ok]).all() and np.isfinite(v.transl_c[ok]).all()
        assert np.allclose(np.linalg.norm(v.up_c[ok], axis=-1), 1.0, atol=1e-4)
    assert main(["regress", str(scene), "--out", str(out)]) == 2  # exists: needs --overwrite
    assert main(["regress", str(scene), "--out", str(out), "--overwrite"]) == 0


@pytest.mark.parametrize("noise_model, bound", [("gaussian", 5.0), ("real", 6.0)])
def test_shipped_weights_find_the_up_direction(tmp_path, noise_model, bound):
    """The benchmark's up-vector target (median under 5 deg) on a small scene of the built-in walk
    at 2 px of noise (3.2 deg measured); with the noise of real detectors (synth's default), which
    the shipped weights were not trained on, the median is 4.0 deg (measured; 6.4 with the weights
    before issue 20's limb-wise placements): bounded at 6."""
    scene = _scene(tmp_path, "phones", frames=45, seed=1, noise_model=noise_model)
    from smartmocap.io.sequence import load_sequence
    from smartmocap.regressor.infer import regress_sequence

    views, info = regress_sequence(load_sequence(scene))
    gt = np.load(scene / "gt.npz")
    errs = []
    for c, v in enumerate(views):
        ok = v.conf > 0
        errs.append(_angle_deg(v.up_c[ok], gt["R_w2c"][c][ok][:, :, 2]))
    assert np.median(np.concatenate(errs)) < bound


def test_pare_output_is_preferred_where_present(tmp_path):
    scene = _scene(tmp_path, "mono-static", frames=20)
    gt = np.load(scene / "gt.npz")
    cam = str(gt["camera_names"][0])
    T = 20
    folder = scene / "regressor" / cam
    folder.mkdir(parents=True)
    np.savez(folder / "pare_output.npz", pose=np.zeros((T, 72), np.float32), betas=np.zeros((T, 10), np.float32),
             pred_cam=np.tile(np.array([0.8, 0.0, 0.1], np.float32), (T, 1)),
             bboxes=np.tile(np.array([960.0, 540.0, 400.0, 400.0], np.float32), (T, 1)), frame_ids=np.arange(T))
    out = tmp_path / "reg"
    assert main(["regress", str(scene), "--out", str(out)]) == 0
    _, _, views = load_regress(out / "regress.npz")
    assert views[0].source == "pare" and (views[0].conf > 0).all()
    assert main(["regress", str(scene), "--out", str(out), "--overwrite", "--no-pare"]) == 0
    assert load_regress(out / "regress.npz")[2][0].source == "regressor"


def test_view_errors_are_zero_for_the_truth_and_see_a_known_offset(tmp_path, body):
    from smartmocap.regressor.evaluate import view_errors, view_truth

    scene = _scene(tmp_path, "mono-static", frames=10)
    gt = np.load(scene / "gt.npz")
    truth = view_truth(gt, 0)
    T = 10
    R_bp = axis_angle_to_matrix(torch.as_tensor(gt["body_pose"].reshape(T, 21, 3), dtype=torch.float64)).numpy()
    v = ViewEstimate(global_orient_c=truth["global_orient_c"].astype(np.float32), transl_c=truth["transl_c"].astype(np.float32),
                     body_pose=R_bp.astype(np.float32), betas=gt["betas"].astype(np.float32),
                     up_c=truth["up_c"].astype(np.float32), conf=np.ones(T, np.float32))
    e = view_errors(v, truth, body)
    for k in ("pa_mpjpe_cm", "mpjpe_cm", "orient_deg", "up_deg", "depth_pct"):
        assert np.abs(e[k]).max() < 0.05, k
    # 10 % farther, up tilted by 3 deg about the camera's x axis
    v.transl_c = v.transl_c * np.float32(1.1)
    a = np.radians(3.0)
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]], np.float32)
    v.up_c = v.up_c @ Rx.T
    e = view_errors(v, truth, body)
    assert np.allclose(e["depth_pct"], 10.0, atol=1e-3) and np.allclose(e["up_deg"], 3.0, atol=1e-3)
    assert np.abs(e["mpjpe_cm"]).max() < 0.05  # root-relative: unchanged by the shift


def _ddp_worker(rank: int, world: int, port: int, clips: str, out: str) -> None:
    import os

    os.environ.update({"MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port), "WORLD_SIZE": str(world),
                       "RANK": str(rank), "LOCAL_RANK": str(rank)})
    cfg = RegressorTrainConfig(data=[clips], out=out, net=RegressorNetConfig(width=16, blocks=1), window=16,
                               batch_size=2, epochs=1, max_steps=2, log_every=1, progress=False, num_threads=1,
                               val_pool=["*"], warmup_steps=0)
    train_regressor(cfg)


def test_distributed_training_on_two_cpu_processes(tmp_path):
    """DDP (gloo) as under torchrun: two ranks share the steps, rank 0 writes the run."""
    import socket

    import torch.multiprocessing as mp

    _write_clips(tmp_path / "clips", 6, frames=40)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "run"
    mp.spawn(_ddp_worker, args=(2, port, str(tmp_path / "clips"), str(out)), nprocs=2, join=True)
    log = (out / "log.csv").read_text().splitlines()
    assert len(log) == 2 and log[1].split(",")[1] == "2"
    assert (out / "weights.pt").is_file()
    meta = (out / "config.yaml").read_text()
    assert "world_size: 2" in meta


def test_regress_sequence_takes_a_format_outside_the_union(tmp_path):
    """MEDIAPIPE_POSE_33 has points the regressor's 28-point union does not know: the shared ones are used."""
    from smartmocap.io.sequence import load_sequence
    from smartmocap.regressor.infer import regress_sequence
    from smartmocap.synth.scene import SynthConfig, make_scene

    make_scene(SynthConfig(out=str(tmp_path / "s"), rig="phones", frames=20, seed=3, keypoint_format="MEDIAPIPE_POSE_33"))
    seq = load_sequence(tmp_path / "s")
    assert seq.keypoint_format.num_keypoints == 33
    views, _ = regress_sequence(seq)
    assert len(views) == 4
    for v in views:
        seen = v.conf > 0
        assert seen.mean() > 0.8 and np.isfinite(v.transl_c[seen]).all()
