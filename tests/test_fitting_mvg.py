"""`fitting.mvg.relative_cameras`: camera poses and 3D keypoints from 2D keypoints on synthetic scenes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from smartmocap import config
from smartmocap.fitting.config import FitConfig, MvgConfig
from smartmocap.fitting.mvg import MvgResult, relative_cameras, structure_spread
from smartmocap.fitting.mvg_solvers import essential_pose, normalize_pixels, sampson_distance, to_pixels
from smartmocap.io.sequence import load_sequence
from smartmocap.synth.scene import SynthConfig, make_scene

# ---------------------------------------------------------------------------------------------
# helpers

def _rot_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Geodesic angle (deg) between rotations ``(..., 3, 3)``."""
    return np.degrees(Rotation.from_matrix((Ra @ np.swapaxes(Rb, -1, -2)).reshape(-1, 3, 3)).magnitude()).reshape(Ra.shape[:-2])


def _centres(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return -np.einsum("...ji,...j->...i", R, t)


def _similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama: ``dst ~ s R src + t`` for point sets ``(n, 3)``."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (a ** 2).sum(1).mean())
    return s, R, mu_d - s * R @ mu_s


class Scene:
    def __init__(self, root):
        self.seq = load_sequence(root)
        names = self.seq.camera_names
        self.K = np.stack([self.seq.cameras[n].K for n in names])
        self.dist = np.stack([self.seq.cameras[n].dist for n in names])
        self.moving = np.array([self.seq.cameras[n].moving for n in names])
        gt = np.load(root / "gt.npz")
        self.R = gt["R_w2c"].astype(np.float64)
        self.t = gt["t_w2c"].astype(np.float64)
        self.kp3d = gt["keypoints3d"].astype(np.float64)
        assert np.array_equal(gt["moving"], self.moving)

    def run(self, seed: int = 0, kp2d: np.ndarray | None = None, dist: np.ndarray | None = None,
            keypoint_format=None, **options) -> MvgResult:
        """``relative_cameras`` on the scene; ``options``: ``MvgConfig`` fields."""
        kp2d = self.seq.kp2d_obs if kp2d is None else kp2d
        return relative_cameras(kp2d, self.K, self.dist if dist is None else dist, self.moving,
                                rng=np.random.default_rng(seed), keypoint_format=keypoint_format,
                                options=MvgConfig(**options))


def _static_errors(sc: Scene, res: MvgResult) -> dict:
    """Static cameras: relative rotation errors (alignment-free), centre errors after a similarity
    alignment of the static centres (% of the rig size), and the alignment."""
    ref = res.info["reference"]
    st = np.nonzero(~sc.moving)[0]
    rel = np.array([_rot_deg(res.R_w2c[c, 0] @ res.R_w2c[ref, 0].T, sc.R[c, 0] @ sc.R[ref, 0].T) for c in st if c != ref])
    ce, cg = _centres(res.R_w2c[st, 0], res.t_w2c[st, 0]), _centres(sc.R[st, 0], sc.t[st, 0])
    s, R, t = _similarity(ce, cg)
    size = float(np.linalg.norm(cg - cg.mean(0), axis=-1).max())
    cen = np.linalg.norm(s * ce @ R.T + t - cg, axis=-1) / size * 100
    return {"rel_deg": rel, "centre_pct": cen, "s": s, "R": R, "t": t, "size": size}


def _moving_errors(sc: Scene, res: MvgResult, c: int) -> tuple[np.ndarray, np.ndarray]:
    """A moving camera, per frame: rotation error relative to the reference camera (alignment-free)
    and centre error (% of the static baseline) in the reference camera's frame, scaled by the baseline."""
    ref = res.info["reference"]
    rot = _rot_deg(res.R_w2c[c] @ res.R_w2c[ref, 0].T, sc.R[c] @ sc.R[ref, 0].T)
    ce, cg = _centres(res.R_w2c, res.t_w2c), _centres(sc.R, sc.t)
    e_ref = np.einsum("ij,ctj->cti", res.R_w2c[ref, 0], ce - ce[ref, 0])
    g_ref = np.einsum("ij,ctj->cti", sc.R[ref, 0], cg - cg[ref, 0])
    other = next(s for s in np.nonzero(~sc.moving)[0] if s != ref)
    base = np.linalg.norm(g_ref[other, 0])
    s = base / np.linalg.norm(e_ref[other, 0])
    return rot, np.linalg.norm(s * e_ref[c] - g_ref[c], axis=-1) / base * 100


# ---------------------------------------------------------------------------------------------
# scenes (module scope: built and solved once)

@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("mvg")
    out = {}
    # precision at a known pixel noise (the gaussian model, 2 px at confidence 1); the noise of
    # real detectors (synth's default) is the "rich-real" scene of test_real_detector_noise
    for rig, frames, seed in (("rich", 60, 3), ("static-ring", 60, 4), ("phones", 80, 5)):
        make_scene(SynthConfig(out=str(root / rig), rig=rig, frames=frames, seed=seed, noise_model="gaussian"))
        out[rig] = Scene(root / rig)
    return out


@pytest.fixture(scope="module")
def results(scenes):
    return {rig: sc.run(keypoint_format=sc.seq.keypoint_format) for rig, sc in scenes.items()}


# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("rig", ["rich", "static-ring", "phones"])
def test_result_layout_and_reference_frame(scenes, results, rig):
    sc, res = scenes[rig], results[rig]
    C, T, K = sc.seq.kp2d_obs.shape[:3]
    assert res.R_w2c.shape == (C, T, 3, 3) and res.t_w2c.shape == (C, T, 3) and res.points_w.shape == (T, K, 3)
    assert res.R_w2c.dtype == res.t_w2c.dtype == res.points_w.dtype == np.float64
    assert res.ok.shape == (C,) and res.ok.all()
    assert np.isfinite(res.R_w2c).all() and np.isfinite(res.t_w2c).all()
    ref = res.info["reference"]
    assert not sc.moving[ref]
    np.testing.assert_allclose(res.R_w2c[ref], np.broadcast_to(np.eye(3), (T, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(res.t_w2c[ref], 0.0, atol=1e-12)
    # rotations are rotations; static cameras repeat one pose
    np.testing.assert_allclose(res.R_w2c @ np.swapaxes(res.R_w2c, -1, -2), np.broadcast_to(np.eye(3), res.R_w2c.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(res.R_w2c), 1.0, atol=1e-9)
    for c in np.nonzero(~sc.moving)[0]:
        assert (res.R_w2c[c] == res.R_w2c[c, :1]).all() and (res.t_w2c[c] == res.t_w2c[c, :1]).all()
    # the reference is the static camera with the most confident detections
    conf = sc.seq.kp2d_obs[..., 2]
    weight = [conf[c][conf[c] >= 0.3].sum() if not sc.moving[c] else -1 for c in range(C)]
    assert ref == int(np.argmax(weight))
    # most keypoints triangulated, all in front of the reference camera, residuals at the noise level
    tri = np.isfinite(res.points_w).all(-1)
    assert tri.mean() > 0.8
    assert (res.points_w[tri][:, 2] > 0).all()
    assert (res.reprojection_px < 4.0).all(), res.reprojection_px
    assert res.info["frame_ok"].shape == (C, T) and res.info["frame_ok"][~sc.moving].all()


@pytest.mark.parametrize("rig", ["rich", "static-ring"])
def test_static_rigs_recover_relative_poses(scenes, results, rig):
    sc, res = scenes[rig], results[rig]
    err = _static_errors(sc, res)
    print(rig, "relative rotation deg", np.round(err["rel_deg"], 3), "centre % of rig", np.round(err["centre_pct"], 3))
    assert np.median(err["rel_deg"]) < 3.0 and err["rel_deg"].max() < 3.0
    assert err["centre_pct"].max() < 5.0
    # the triangulated body matches the truth under the same alignment
    X = res.points_w
    tri = np.isfinite(X).all(-1) & np.isfinite(sc.kp3d).all(-1)
    d = np.linalg.norm(err["s"] * X[tri] @ err["R"].T + err["t"] - sc.kp3d[tri], axis=-1)
    assert np.median(d) < 0.03, np.median(d)


def test_body_scale_is_nominal_and_baseline_scale_is_unit(scenes, results):
    for rig, res in results.items():
        assert res.info["scale"]["mode"] == "body"
        err = _static_errors(scenes[rig], res)
        assert abs(err["s"] - 1.0) < 0.1, (rig, err["s"])  # the stand-in body is close to the nominal limbs
    sc = scenes["static-ring"]
    res = sc.run()
    assert res.info["scale"]["mode"] == "baseline"
    i, j = res.info["scale"]["pair"]
    ci, cj = _centres(res.R_w2c[[i, j], 0], res.t_w2c[[i, j], 0])
    assert abs(np.linalg.norm(ci - cj) - 1.0) < 1e-9
    # same cameras up to scale as with the body scale
    np.testing.assert_allclose(res.R_w2c, results["static-ring"].R_w2c, atol=1e-9)
    with pytest.raises(ValueError, match="keypoint_format"):
        sc.run(scale="body")


def test_phones_moving_cameras_per_frame(scenes, results):
    sc, res = scenes["phones"], results["phones"]
    err = _static_errors(sc, res)
    assert err["rel_deg"].max() < 3.0
    for c in np.nonzero(sc.moving)[0]:
        rot, cen = _moving_errors(sc, res, c)
        print("phones moving cam", c, "rotation deg median/p90", np.median(rot).round(3), np.percentile(rot, 90).round(3),
              "centre % of baseline median", np.median(cen).round(2))
        assert np.median(rot) < 5.0 and np.percentile(rot, 90) < 5.0
        assert np.median(cen) < 5.0
        assert res.info["frame_ok"][c].mean() > 0.9


def test_rich_moving_camera(scenes, results):
    sc, res = scenes["rich"], results["rich"]
    (c,) = np.nonzero(sc.moving)[0]
    rot, _ = _moving_errors(sc, res, c)
    assert np.median(rot) < 5.0


def test_moving_frames_without_points_are_interpolated(scenes):
    sc = scenes["phones"]
    c = int(np.nonzero(sc.moving)[0][0])
    kp = sc.seq.kp2d_obs.copy()
    gap = np.arange(30, 40)
    kp[c, gap] = 0.0  # the camera detects nothing in these frames
    res = sc.run(kp2d=kp)
    ok = res.info["frame_ok"][c]
    assert not ok[gap].any() and ok[:30].all()
    assert np.isfinite(res.R_w2c[c, gap]).all() and np.isfinite(res.t_w2c[c, gap]).all()
    rot, _ = _moving_errors(sc, res, c)
    assert np.median(rot[gap]) < 5.0, rot[gap]


def test_static_camera_without_detections_is_not_placed(scenes):
    sc = scenes["static-ring"]
    kp = sc.seq.kp2d_obs.copy()
    ref = int(np.argmax([kp[c, ..., 2].sum() for c in range(len(kp))]))
    blind = (ref + 1) % len(kp)
    kp[blind] = 0.0
    res = sc.run(kp2d=kp)
    assert not res.ok[blind] and res.ok.sum() == len(kp) - 1
    assert np.isnan(res.R_w2c[blind]).all() and np.isnan(res.t_w2c[blind]).all() and np.isnan(res.reprojection_px[blind])
    rel = np.array([_rot_deg(res.R_w2c[c, 0] @ res.R_w2c[ref, 0].T, sc.R[c, 0] @ sc.R[ref, 0].T)
                    for c in range(len(kp)) if c not in (ref, blind)])
    assert rel.max() < 3.0


def test_lens_distortion_is_removed(scenes):
    sc = scenes["static-ring"]
    dist = np.tile([-0.25, 0.08, 1e-3, -5e-4, -0.01], (len(sc.K), 1))
    kp = sc.seq.kp2d_obs.astype(np.float64).copy()
    # distort the (undistorted) synthetic detections
    xn = normalize_pixels(kp, sc.K, None)
    for c in range(len(kp)):
        kp[c, ..., :2] = to_pixels(xn[c], sc.K[c], dist[c])
    # round trip of the pixel model
    np.testing.assert_allclose(normalize_pixels(kp, sc.K, dist), xn, atol=1e-9)
    res = sc.run(kp2d=kp, dist=dist)
    err = _static_errors(sc, res)
    assert err["rel_deg"].max() < 3.0 and err["centre_pct"].max() < 5.0
    assert (res.reprojection_px < 4.0).all()  # residuals in raw (distorted) pixels
    # the same solution as on the undistorted detections, to round-off
    plain = sc.run()
    np.testing.assert_allclose(res.R_w2c, plain.R_w2c, atol=1e-6)
    np.testing.assert_allclose(res.t_w2c, plain.t_w2c, atol=1e-6)
    np.testing.assert_allclose(res.reprojection_px, plain.reprojection_px, rtol=0.05)  # distorted vs undistorted pixels


def test_same_rng_same_result(scenes, results):
    sc = scenes["phones"]
    again = sc.run(keypoint_format=sc.seq.keypoint_format)
    first = results["phones"]
    for name in ("R_w2c", "t_w2c", "points_w", "reprojection_px"):
        assert np.array_equal(getattr(first, name), getattr(again, name), equal_nan=True), name
    assert np.array_equal(first.ok, again.ok)


def test_fewer_than_two_static_cameras_raise():
    rng = np.random.default_rng(0)
    kp = np.concatenate([rng.uniform(0, 1000, (3, 10, 25, 2)), np.ones((3, 10, 25, 1))], -1)
    K = np.tile(np.array([[1000.0, 0, 500], [0, 1000, 500], [0, 0, 1]]), (3, 1, 1))
    for moving in ([True, True, False], [True, True, True]):
        with pytest.raises(ValueError, match="needs two or more static cameras"):
            relative_cameras(kp, K, None, np.array(moving), rng=rng)
    with pytest.raises(ValueError, match="needs two or more static cameras"):
        relative_cameras(kp[:1], K[:1], None, np.array([False]), rng=rng)


def test_bad_shapes_raise():
    kp = np.zeros((2, 5, 25, 3))
    K = np.tile(np.eye(3), (2, 1, 1))
    with pytest.raises(ValueError, match="kp2d"):
        relative_cameras(kp[..., :2], K, None, np.array([False, False]))
    with pytest.raises(ValueError, match="K must be"):
        relative_cameras(kp, K[:1], None, np.array([False, False]))
    with pytest.raises(ValueError, match="dist"):
        relative_cameras(kp, K, np.zeros((2, 3)), np.array([False, False]))
    with pytest.raises(ValueError, match="no pair of static cameras"):
        relative_cameras(kp, K, None, np.array([False, False]))  # nothing detected


def test_reference_without_partner_falls_back_to_another_pair(scenes):
    sc = scenes["static-ring"]
    kp = sc.seq.kp2d_obs.copy()
    # camera 0 has the most confident detections but shares no frame with the others
    kp[0, 30:] = 0.0
    kp[0, :30, :, 2] = np.where(kp[0, :30, :, 2] > 0, 1.0, 0.0)
    kp[1:, :30] = 0.0
    res = sc.run(kp2d=kp)
    assert not res.ok[0] and res.ok[1:].all()
    ref = res.info["reference"]
    assert ref != 0 and 0 not in res.info["initial_pair"]
    np.testing.assert_allclose(res.R_w2c[ref, 0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(res.t_w2c[ref, 0], 0.0, atol=1e-12)
    i, j = res.info["scale"]["pair"]
    assert i == ref
    assert abs(np.linalg.norm(_centres(res.R_w2c[j, 0], res.t_w2c[j, 0])) - 1.0) < 1e-9
    rel = [_rot_deg(res.R_w2c[c, 0] @ res.R_w2c[ref, 0].T, sc.R[c, 0] @ sc.R[ref, 0].T) for c in (1, 2, 3)]
    assert max(rel) < 3.0


def test_moving_camera_seen_in_one_frame_and_smoothing_off(scenes):
    sc = scenes["phones"]
    c = int(np.nonzero(sc.moving)[0][0])
    kp = sc.seq.kp2d_obs.copy()
    keep = kp[c, 10].copy()
    kp[c] = 0.0
    kp[c, 10] = keep
    res = sc.run(kp2d=kp)
    assert res.ok[c] and res.info["frame_ok"][c].sum() == 1 and res.info["frame_ok"][c, 10]
    assert (res.R_w2c[c] == res.R_w2c[c, 10]).all()  # held over every other frame
    kp[c, 10] = 0.0
    res = sc.run(kp2d=kp)
    assert not res.ok[c] and np.isnan(res.R_w2c[c]).all() and res.ok[np.arange(len(kp)) != c].all()
    # per-frame PnP only (no temporal refinement) is less accurate but still within a few degrees
    res = sc.run(smooth_rot=0.0, smooth_pos=0.0)
    assert "track" not in res.info["moving"][c]
    rot, _ = _moving_errors(sc, res, c)
    assert np.median(rot) < 5.0


def test_sampson_distance_zero_on_the_epipolar_geometry_and_known_off_it():
    R = Rotation.from_rotvec([0.0, 0.3, 0.0]).as_matrix()
    t = np.array([1.0, 0.0, 0.0])
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
    X = np.random.default_rng(0).uniform([-1, -1, 4], [1, 1, 6], (20, 3))
    x1 = X[:, :2] / X[:, 2:]
    Y = X @ R.T + t
    x2 = Y[:, :2] / Y[:, 2:]
    assert np.allclose(sampson_distance(E, x1, x2), 0.0, atol=1e-12)
    # t along x: epipolar lines in image 2 are horizontal for points at infinity ... a vertical shift
    # of one point moves it off its line by about that shift (first-order Sampson distance)
    x2b = x2.copy()
    x2b[0, 1] += 1e-3
    d = sampson_distance(E, x1, x2b)
    assert 0.3e-3 < d[0] < 1e-3 and np.allclose(d[1:], 0.0, atol=1e-12)


def test_essential_recovers_the_pose_with_outliers():
    rng = np.random.default_rng(1)
    R = Rotation.from_rotvec([0.1, -1.2, 0.05]).as_matrix()
    t = np.array([0.8, 0.1, 0.6])
    t /= np.linalg.norm(t)
    X = rng.uniform([-1, -1, 4], [1, 1, 7], (400, 3))
    x1 = X[:, :2] / X[:, 2:]
    Y = X @ R.T + t
    x2 = Y[:, :2] / Y[:, 2:] + rng.normal(0, 1e-3, (400, 2))
    out = rng.random(400) < 0.3
    x2[out] = rng.uniform(-0.3, 0.3, (int(out.sum()), 2))
    Re, te, inl = essential_pose(x1, x2, 3e-3, np.random.default_rng(0))
    assert _rot_deg(Re, R) < 1.0 and float(te @ t) > 0.99
    assert inl[~out].mean() > 0.9 and inl[out].mean() < 0.2


def test_several_initial_pairs_are_tried_and_the_best_is_kept(scenes):
    sc = scenes["rich"]
    res = sc.run(keypoint_format=sc.seq.keypoint_format, init_pairs=3)
    tried = res.info["initial_pairs_tried"]
    assert len(tried) == 3 and res.info["initial_pair"] in [tuple(t["pair"]) for t in tried]
    best = min(tried, key=lambda r: (-r["placed"], r["median_px"]))
    assert tuple(best["pair"]) == res.info["initial_pair"]
    one = sc.run(keypoint_format=sc.seq.keypoint_format, init_pairs=1)
    assert len(one.info["initial_pairs_tried"]) == 1


def test_real_detector_noise(tmp_path):
    """The noise of real detectors (synth's default: 2.2 % of the body's image height and gross
    errors on a third of some limb points) still gives the rich rig's static cameras, only less
    precisely than at 2 px: measured 2.6 deg median / 3.1 deg worst relative rotation."""
    make_scene(SynthConfig(out=str(tmp_path), rig="rich", frames=60, seed=3))
    sc = Scene(tmp_path)
    assert sc.seq.kp2d_obs.shape[0] == 8
    res = sc.run(keypoint_format=sc.seq.keypoint_format)
    assert res.ok[~sc.moving].all()
    err = _static_errors(sc, res)
    assert np.median(err["rel_deg"]) < 5.0 and err["rel_deg"].max() < 8.0, err["rel_deg"]
    assert err["centre_pct"].max() < 10.0, err["centre_pct"]
    # residuals at the real noise level, far above the gaussian scenes' < 4 px
    assert (res.reprojection_px[~sc.moving] > 4.0).all() and (res.reprojection_px[~sc.moving] < 40.0).all()


def test_structure_spread_is_the_principal_standard_deviations():
    rng = np.random.default_rng(0)
    P = rng.standard_normal((400, 25, 3)) * np.array([0.1, 0.6, 0.05])  # a thin vertical-ish stick
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    P = P @ R.T + np.array([3.0, -1.0, 0.9])  # rotation and offset change nothing
    P[::7, 3] = np.nan  # missing points are left out
    np.testing.assert_allclose(structure_spread(P), [0.6, 0.1, 0.05], rtol=0.02)
    line = np.zeros((10, 2, 3))
    line[:, 0, 2] = np.arange(10.0)
    line[:, 1] = np.nan
    s = structure_spread(line)
    np.testing.assert_allclose(s, [np.std(np.arange(10.0)), 0.0, 0.0], atol=1e-9)
    assert np.isnan(structure_spread(np.full((2, 1, 3), np.nan))).all()


def test_keyword_overrides_are_options(scenes):
    """``relative_cameras(..., name=value)`` replaces that field of ``options`` (the keywords of the
    former signature keep working); an unknown name is a TypeError."""
    sc = scenes["static-ring"]
    args = (sc.seq.kp2d_obs, sc.K, sc.dist, sc.moving)
    a = relative_cameras(*args, rng=np.random.default_rng(1), options=MvgConfig(init_pairs=1, min_conf=0.5))
    b = relative_cameras(*args, rng=np.random.default_rng(1), options=MvgConfig(min_conf=0.5), init_pairs=1)
    c = relative_cameras(*args, rng=np.random.default_rng(1), init_pairs=1, min_conf=0.5)
    for r in (b, c):
        for name in ("R_w2c", "t_w2c", "points_w", "reprojection_px"):
            assert np.array_equal(getattr(a, name), getattr(r, name), equal_nan=True), name
    assert len(a.info["initial_pairs_tried"]) == 1
    with pytest.raises(TypeError):
        relative_cameras(*args, not_a_knob=1)


def test_options_are_the_fit_configs_init_mvg():
    """``MvgConfig`` is ``init.mvg`` of the fit config: every field documented, set from YAML."""
    assert FitConfig().init.mvg == MvgConfig()
    fields = {fi.key: fi for fi in config.describe(FitConfig) if fi.key.startswith("init.mvg.")}
    assert {"init.mvg.min_conf", "init.mvg.scale", "init.mvg.ransac_px", "init.mvg.init_pairs"} <= set(fields)
    assert all(fi.doc for fi in fields.values()), [k for k, fi in fields.items() if not fi.doc]
    cfg = config.from_dict(FitConfig, {"init": {"mvg": {"init_pairs": 1, "scale": "baseline", "smooth_rot": 0}}})
    assert cfg.init.mvg == MvgConfig(init_pairs=1, scale="baseline", smooth_rot=0.0)
    assert isinstance(cfg.init.mvg.smooth_rot, float)
