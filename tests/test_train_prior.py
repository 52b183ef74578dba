import csv
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import Dataset, DistributedSampler

from smartmocap.body.motion import motion_features
from smartmocap.cli.main import main
from smartmocap.data.clips import oversample
from smartmocap.data.poses import PoseFrameDataset
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot
from smartmocap.priors import MotionVAE, PoseVAE, PoseVAEConfig
from smartmocap.priors.losses import kl_weight, motion_vae_loss, pose_joints
from smartmocap.priors.tasks import TASKS, MotionTask, PoseTask, make_task
from smartmocap.priors.train import train_prior
from smartmocap.priors.train_config import PRIORS, TrainConfig, load_config
from smartmocap.train.loop import LoopConfig, NonFiniteLossError, learning_rate

CONFIGS = Path(__file__).resolve().parent.parent / "configs" / "prior"


class TinyWindows(Dataset):
    """Random smooth motion windows: valid global rotations, smooth positions."""

    def __init__(self, n: int, seed: int, nan_item: int | None = None):
        # 3 shared motion patterns (fixed seed) mixed by per-window coefficients (data set seed)
        pg, g = torch.Generator().manual_seed(123), torch.Generator().manual_seed(seed)
        t = torch.linspace(0, 1, 25)[None, :, None, None]
        base_aa, drift_aa = torch.randn(2, 3, 1, 22, 3, generator=pg) * 0.5
        base_pos, drift_pos = torch.randn(2, 3, 1, 22, 3, generator=pg) * 0.3
        c = torch.randn(n, 3, 1, 1, 1, generator=g)
        aa = (c * (base_aa + drift_aa * t)).sum(1) + 0.5 * torch.sin(3.0 * t + c[:, :1, 0] * 0)
        pos = (c * (base_pos + drift_pos * t)).sum(1)
        self.x = motion_features(rot.axis_angle_to_matrix(aa), pos).float()
        if nan_item is not None:
            self.x[nan_item, 3, 4, 2] = float("nan")

    def __len__(self):
        return self.x.shape[0]

    def __getitem__(self, i):
        return {"x": self.x[i], "clip": i // 4}


def _stats(ds):
    flat = ds.x.reshape(-1, 198)
    return flat.mean(0), flat.std(0)


def _cfg(tmp_path, **kw):
    base = dict(prior="motion", out=str(tmp_path / "run"), width=16, latent=8, epochs=8, batch_size=8,
                lr=3e-3, val_every=2, num_threads=1, progress=False, seed=0)
    base.update(kw)
    return TrainConfig(**base)


def _log(run):
    with open(Path(run) / "log.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_cyclic_kl_annealing_schedule():
    assert [kl_weight(e) for e in (0, 5, 10, 15, 19.9, 20, 22.5, 30, 40)] == pytest.approx(
        [0.0, 0.5, 1.0, 1.0, 1.0, 0.0, 0.25, 1.0, 0.0])
    assert kl_weight(3.0, cycle_epochs=0) == 1.0  # constant


def test_motion_loss_numbers():
    xn = torch.zeros(2, 25, 198)
    rec_x = torch.full_like(xn, 0.5)
    mu, logvar = torch.zeros(2, 4), torch.zeros(2, 4)
    loss, rec, kl = motion_vae_loss(rec_x, xn, mu, logvar, w_kl=1.0)
    assert float(rec) == pytest.approx(0.25) and float(kl) == pytest.approx(0.0) and float(loss) == pytest.approx(1.25)
    mu = torch.tensor([[1.0, 0.0, 0.0, 0.0]]).expand(2, 4)  # KL = 0.5 * mu^2, averaged over 4 dims
    _, _, kl = motion_vae_loss(rec_x, xn, mu, logvar, w_kl=1.0)
    assert float(kl) == pytest.approx(0.125)


def test_learning_rate_schedules():
    c = TrainConfig(lr=1e-3, min_lr=1e-4, lr_schedule="cosine", warmup_steps=10)
    assert learning_rate(c, 0, 110) == pytest.approx(1e-4)
    assert learning_rate(c, 10, 110) == pytest.approx(1e-3)
    assert learning_rate(c, 60, 110) == pytest.approx(5.5e-4)
    assert learning_rate(c, 110, 110) == pytest.approx(1e-4)
    assert learning_rate(LoopConfig(lr=3e-5), 500, 1000) == 3e-5


def test_fifty_steps_lower_the_loss_and_write_the_run(tmp_path):
    train, val = TinyWindows(64, 0), TinyWindows(16, 1)
    cfg = _cfg(tmp_path, max_steps=50, epochs=20, width=32, latent=32, weight_decay=0.0)
    run = train_prior(cfg, datasets=(train, val), stats=_stats(train))
    rows = _log(run)
    assert len(rows) == 7 and int(rows[-1]["step"]) == 50  # 8 steps per epoch, stopped in epoch 7
    rec = [float(r["train_rec"]) for r in rows]
    assert rec[-1] < 0.85 * rec[0]
    assert float(rows[-1]["train_loss"]) < float(rows[0]["train_loss"])
    for f in ("config.yaml", "log.csv", "loss.png", "last.pt", "best.pt", "weights.pt"):
        assert (run / f).is_file(), f
    assert (run / "loss.png").read_bytes()[:4] == b"\x89PNG"
    val_rows = [r for r in rows if r["val_mpjpe_cm"]]
    assert [int(r["epoch"]) for r in val_rows] == [2, 4, 6, 7]
    assert all(0 < float(r["val_mpjpe_cm"]) < 1000 and 0 < float(r["val_rot_deg"]) < 180 for r in val_rows)
    ck = torch.load(run / "last.pt", weights_only=True)
    assert set(ck) >= {"model_state", "optimizer_state", "config", "stats", "epoch", "best_val"}
    assert ck["epoch"] == 6  # epoch 7 was cut short by max_steps and is not counted
    assert ck["config"]["width"] == 32 and ck["stats"]["mean"].shape == (198,)
    m = MotionVAE.load(run / "weights.pt")
    assert torch.allclose(m.feat_mean, _stats(train)[0])
    # the resolved config is written next to the outputs
    assert load_config(run / "config.yaml") == cfg  # and can be used to rerun
    text = (run / "config.yaml").read_text()
    assert "width: 32" in text and "max_steps: 50" in text


def test_resume_continues_exactly(tmp_path):
    train, val = TinyWindows(32, 0), TinyWindows(8, 1)
    stats = _stats(train)
    full = train_prior(_cfg(tmp_path, out=str(tmp_path / "a"), epochs=4), datasets=(train, val), stats=stats)
    part = train_prior(_cfg(tmp_path, out=str(tmp_path / "b"), epochs=4, max_steps=8), datasets=(train, val),
                       stats=stats)
    assert torch.load(part / "last.pt", weights_only=True)["epoch"] == 2
    resumed = train_prior(_cfg(tmp_path, out=str(tmp_path / "b"), epochs=4), resume=part / "last.pt",
                          datasets=(train, val), stats=None)
    a = torch.load(full / "last.pt", weights_only=True)
    b = torch.load(resumed / "last.pt", weights_only=True)
    assert b["epoch"] == 4 and b["step"] == a["step"] == 16
    for k in a["model_state"]:
        assert torch.allclose(a["model_state"][k], b["model_state"][k], atol=1e-6), k
    rows = _log(resumed)
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3, 4]  # appended to the same log


def test_nan_stops_with_epoch_step_and_batch(tmp_path):
    train = TinyWindows(16, 0, nan_item=5)
    mean, std = _stats(TinyWindows(16, 0))
    cfg = _cfg(tmp_path, batch_size=16)
    with pytest.raises(NonFiniteLossError, match=r"input batch at epoch 0, step 0, batch 0 \(clips \[.*1.*\]\)"):
        train_prior(cfg, datasets=(train, None), stats=(mean, std))
    saved = torch.load(tmp_path / "run" / "nonfinite_batch.pt", weights_only=True)
    assert (saved["epoch"], saved["step"], saved["batch_index"]) == (0, 0, 0)
    assert not torch.isfinite(saved["batch"]["x"]).all()
    assert not (tmp_path / "run" / "last.pt").exists()  # no checkpoint of the diverged weights


def test_resume_needs_a_checkpoint_of_the_trained_model(tmp_path):
    PoseVAE(PoseVAEConfig(hidden=16, latent=4)).save(tmp_path / "p.pt")
    train = TinyWindows(16, 0)
    with pytest.raises(InputError, match="checkpoint holds a pose_vae but the config trains the motion prior"):
        train_prior(_cfg(tmp_path, epochs=1), resume=tmp_path / "p.pt", datasets=(train, None))


def _epoch_order(ds, seed=0, epoch=0):
    s = DistributedSampler(ds, num_replicas=1, rank=0, shuffle=True, seed=seed, drop_last=True)
    s.set_epoch(epoch)
    return list(s)


def test_nan_inside_a_log_window_names_its_exact_step(tmp_path):
    """The finiteness check runs every log_every steps, yet names the first bad step exactly."""
    train = TinyWindows(64, 0)  # batch 8: 8 steps per epoch
    stats = _stats(train)
    bad_item = _epoch_order(train)[5 * 8 + 3]  # in the 6th batch of epoch 0 (step 5)
    train.x[bad_item, 7, 2, 4] = float("inf")
    cfg = _cfg(tmp_path, log_every=4, epochs=2)
    with pytest.raises(NonFiniteLossError) as e:
        train_prior(cfg, datasets=(train, None), stats=stats)
    assert (e.value.epoch, e.value.step, e.value.batch) == (0, 5, 5)
    assert e.value.window == (4, 7) and bad_item // 4 in e.value.clips
    msg = str(e.value)
    assert "from NaN/inf in the input batch at epoch 0, step 5, batch 5" in msg and "steps 4-7" in msg
    saved = torch.load(tmp_path / "run" / "nonfinite_batch.pt", weights_only=True)
    assert (saved["step"], saved["batch_index"], saved["window_steps"]) == (5, 5, [4, 7])
    assert torch.equal(saved["batch"]["x"].isinf().nonzero()[:, 1:], torch.tensor([[7, 2, 4]]))
    assert not math.isfinite(saved["loss"])
    assert not (tmp_path / "run" / "last.pt").exists()


def test_diverging_weights_stop_without_blaming_the_input(tmp_path):
    train = TinyWindows(32, 0)
    cfg = _cfg(tmp_path, lr=1e30, log_every=3, epochs=3)
    with pytest.raises(NonFiniteLossError, match=r"non-finite loss \((nan|inf)\) at epoch \d+, step \d+") as e:
        train_prior(cfg, datasets=(train, None), stats=_stats(train))
    assert "input batch" not in str(e.value)
    lo, hi = e.value.window
    assert lo <= e.value.step <= hi and hi - lo < 3


_SYNCS = ("item", "tolist", "__bool__", "__float__", "__int__", "numpy", "cpu")


def _count_host_syncs(monkeypatch) -> Counter:
    """Count tensor -> host reads (``.item()``, ``bool(t)``, ...) by the calling code's file.
    Not counted: the optimizer's CPU step counters, and the data sets and DataLoader, which
    work on CPU tensors before the batch goes to the device."""
    counts: Counter = Counter()
    for name in _SYNCS:
        orig = getattr(torch.Tensor, name)

        def wrapped(self, *a, _orig=orig, _name=name, **k):
            caller = sys._getframe(1).f_code.co_filename.replace("\\", "/")
            if not any(f"/{d}/" in caller for d in ("torch/optim", "torch/utils/data", "smartmocap/data", "tests")):
                counts[(_name, Path(caller).name)] += 1
            return _orig(self, *a, **k)

        monkeypatch.setattr(torch.Tensor, name, wrapped)
    return counts


@pytest.mark.parametrize("prior", [
    "motion",
    "pose",
])
def test_hot_loop_has_no_per_step_host_sync(tmp_path, monkeypatch, prior):
    """Host reads do not grow with the number of steps, except for the log-step checks."""
    g = torch.Generator().manual_seed(0)
    poses = 0.3 * torch.randn(64, 21, 3, generator=g)

    def syncs(n_items: int, log_every: int, name: str) -> int:
        if prior == "motion":
            train, stats = TinyWindows(n_items, 0), _stats(TinyWindows(n_items, 0))
            cfg = _cfg(tmp_path, out=str(tmp_path / name), epochs=1, log_every=log_every, mirror=True)
        else:
            train, stats = PoseFrameDataset([poses[:n_items]]), None
            cfg = _cfg(tmp_path, out=str(tmp_path / name), epochs=1, log_every=log_every, mirror=True, prior="pose",
                       pose_hidden=16, pose_latent=4)
        counts = _count_host_syncs(monkeypatch)
        train_prior(cfg, datasets=(train, None), stats=stats, rest_joints=torch.zeros(22, 3))
        monkeypatch.undo()
        return sum(counts.values())

    two_steps, eight_steps = syncs(16, 100, "a"), syncs(64, 100, "b")
    assert two_steps == eight_steps > 0  # one epoch's reads: the end-of-epoch check, log row, checkpoint
    every_step = syncs(64, 1, "c")  # a check after every one of the 8 steps
    assert every_step > eight_steps and (every_step - eight_steps) % 8 == 0


def test_existing_run_needs_overwrite(tmp_path):
    train = TinyWindows(16, 0)
    cfg = _cfg(tmp_path, epochs=1)
    train_prior(cfg, datasets=(train, None), stats=_stats(train))
    with pytest.raises(InputError, match="already holds a training run.*overwrite"):
        train_prior(cfg, datasets=(train, None), stats=_stats(train))
    train_prior(cfg, datasets=(train, None), stats=_stats(train), overwrite=True)
    assert len(_log(tmp_path / "run")) == 1


def test_tasks_give_the_loop_everything_it_needs():
    motion, pose = make_task(TrainConfig(prior="motion", width=16, latent=8)), make_task(TrainConfig(prior="pose"))
    assert isinstance(motion, MotionTask) and isinstance(pose, PoseTask) and tuple(TASKS) == PRIORS == ("motion", "pose")
    assert motion.metric_names[0] == "val_mpjpe_cm" and pose.metric_names[0] == "val_rot_deg"
    assert isinstance(motion.build_model(), MotionVAE) and isinstance(pose.build_model(), PoseVAE)
    m = motion.build_model().eval()
    batch = {"x": TinyWindows(4, 0).x}
    with torch.no_grad():
        sums = motion.eval_sums(m, batch, torch.device("cpu"))
    assert sums.shape == (len(motion.metric_names) + 1,) and sums.dtype == torch.float64 and float(sums[-1]) == 4
    loss, terms = motion.loss(m.train(), batch, torch.device("cpu"), torch.Generator().manual_seed(0), 0.5)
    assert loss.dim() == 0 and set(terms) == set(motion.terms)
    loss, rec, kl = float(loss.detach()), float(terms["rec"].detach()), float(terms["kl"].detach())
    assert loss == pytest.approx(5.0 * rec + 0.5 * kl, rel=1e-5)


def test_pose_prior_trains(tmp_path):
    g = torch.Generator().manual_seed(0)
    poses = [0.3 * torch.randn(40, 21, 3, generator=g) for _ in range(4)]
    train, val = PoseFrameDataset(poses[:3]), PoseFrameDataset(poses[3:])
    assert len(train) == 120 and train[41]["clip"] == 1 and train[41]["body_pose"].shape == (21, 3)
    rest = torch.randn(22, 3, generator=g) * 0.2
    cfg = _cfg(tmp_path, prior="pose", pose_hidden=64, pose_latent=8, batch_size=20, epochs=12, val_every=1,
               lr=3e-3)
    run = train_prior(cfg, datasets=(train, val), rest_joints=rest)
    rows = _log(run)
    assert float(rows[-1]["train_rot"]) < 0.7 * float(rows[0]["train_rot"])
    assert all(0 < float(r["val_rot_deg"]) < 180 and float(r["val_mpjpe_cm"]) > 0 for r in rows)
    m = PoseVAE.load(run / "weights.pt")
    assert m.cfg.latent == 8


def test_pose_joints_identity_pose_is_rest():
    rest = torch.randn(22, 3, generator=torch.Generator().manual_seed(1))
    eye = torch.eye(3).expand(2, 21, 3, 3)
    assert torch.allclose(pose_joints(eye, rest), rest.expand(2, 22, 3), atol=1e-6)


def test_shipped_configs_load():
    paper = load_config(CONFIGS / "paper.yaml")
    assert (paper.prior, paper.width, paper.latent, paper.window, paper.batch_size, paper.lr) == (
        "motion", 1024, 1024, 25, 30, 3e-5)
    assert (paper.kl_cycle_epochs, paper.kl_ramp_epochs, paper.rec_weight, paper.windows_per_clip) == (20, 10, 5, 1)
    cpu = load_config(CONFIGS / "cpu.yaml")
    assert cpu.prior == "motion" and cpu.device == "cpu" and cpu.windows_per_clip > 1
    assert load_config(CONFIGS / "pose.yaml").prior == "pose"


def test_config_errors(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("prior: motion\nwidht: 3\n")
    with pytest.raises(InputError, match="widht"):
        load_config(p)
    p.write_text("prior: motion\nwidth: big\n")
    with pytest.raises(InputError, match="width"):
        load_config(p)
    p.write_text("prior: shape\n")
    with pytest.raises(InputError, match="prior"):
        load_config(p)
    p.write_text("prior: motion\nspeed_range: [1.3, 0.8]\n")
    with pytest.raises(InputError, match="speed_range"):
        load_config(p)
    p.write_text("prior: motion\nspeed_range: [0.8, 1.25]\n")
    assert load_config(p).speed_range == [0.8, 1.25]


def test_cli_bad_data_folder(tmp_path, capsys):
    rc = main(["train-prior", "--config", str(CONFIGS / "cpu.yaml"), "--data", str(tmp_path / "nope"),
               "--out", str(tmp_path / "run")])
    assert rc == 2 and "data folder not found" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    rc = main(["train-prior", "--config", str(CONFIGS / "cpu.yaml"), "--data", str(tmp_path / "empty"),
               "--out", str(tmp_path / "run")])
    assert rc == 2 and "no .npz clips" in capsys.readouterr().err


def _write_clips(folder: Path, n: int, frames: int = 60):
    folder.mkdir()
    g = np.random.default_rng(0)
    for i in range(n):
        t = np.linspace(0, 2, frames)[:, None]
        poses = np.zeros((frames, 72), np.float32)
        poses[:, 3:66] = 0.2 * np.sin(t * (1 + g.random((1, 63)) * 3) + g.random((1, 63)) * 6)
        poses[:, 0] = math.pi / 2  # Y-up body to the Z-up world
        trans = np.concatenate([t * 0.5, 0 * t, 0.9 + 0 * t], 1).astype(np.float32)
        np.savez(folder / f"clip{i}.npz", poses=poses, trans=trans, betas=np.zeros(10, np.float32),
                 gender="neutral", mocap_framerate=30.0)


@pytest.mark.parametrize("config", ["pose.yaml", "cpu.yaml"])
def test_cli_trains_on_a_clip_folder(tmp_path, config):
    _write_clips(tmp_path / "clips", 5)
    out = tmp_path / "run"
    args = ["train-prior", "--config", str(CONFIGS / config), "--data", str(tmp_path / "clips"), "--out", str(out),
            "--max-steps", "3", "--batch-size", "4", "--no-progress", "--set", "log_every=2", "--set", "seed=5"]
    assert main(args) == 0
    assert (out / "weights.pt").is_file() and (out / "config.yaml").is_file()
    resolved = load_config(out / "config.yaml")
    assert (resolved.log_every, resolved.seed, resolved.batch_size) == (2, 5, 4)
    assert resolved.data == [str(tmp_path / "clips")]
    assert main(args) == 2  # the run exists: needs --overwrite
    assert main(["train-prior", "--resume", str(out / "last.pt"), "--max-steps", "4", "--no-progress"]) == 0
    assert int(_log(out)[-1]["step"]) == 4


def test_mirror_augmentation():
    from smartmocap.body.motion import features_to_rotations
    from smartmocap.priors.augment import mirror_body_pose, mirror_features, mirror_permutation

    perm = mirror_permutation()
    assert perm[1] == 2 and perm[16] == 17 and perm[0] == 0 and perm[15] == 15 and len(perm) == 22
    x = TinyWindows(2, 3).x
    xm = mirror_features(x)
    assert torch.allclose(mirror_features(xm), x)
    M = torch.diag(torch.tensor([-1.0, 1.0, 1.0]))
    R = features_to_rotations(x)
    assert torch.allclose(features_to_rotations(xm), (M @ R @ M)[..., perm, :, :], atol=1e-5)
    assert torch.allclose(xm[..., 6:], (x[..., 6:] * torch.tensor([-1.0, 1.0, 1.0]))[..., perm, :])
    bp = 0.5 * torch.randn(3, 21, 3, generator=torch.Generator().manual_seed(0))
    bpm = mirror_body_pose(bp)
    Rb = rot.axis_angle_to_matrix(bp)
    assert torch.allclose(rot.axis_angle_to_matrix(bpm), (M @ Rb @ M)[..., [p - 1 for p in perm[1:]], :, :], atol=1e-5)


def test_oversample_repeats_matching_clips_and_validates():
    paths = [Path("d1/dataset-1_walk_001.npz"), Path("d2/dataset-2_run_normal_004.npz")]
    out = oversample(paths, {"dataset-1_*": 3})
    assert out.count(paths[0]) == 3 and out.count(paths[1]) == 1
    assert oversample(paths, {}) == paths
    with pytest.raises(InputError, match="oversample factors must be >= 1"):
        TrainConfig(oversample={"dataset-1_*": 0}).validate()
