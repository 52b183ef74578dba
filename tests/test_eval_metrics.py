"""The paper's metrics (eval/metrics.py) on hand-made cases: each test asserts a known value."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from smartmocap.body.model import load_body_model
from smartmocap.errors import InputError
from smartmocap.eval import metrics as M
from smartmocap.eval import motion_quality as MQ
from smartmocap.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from smartmocap.io.results import load_result
from smartmocap.synth.scene import SynthConfig, make_scene

FRAMES = 24
METRICS = ("mcpe_cm", "mcoe_rad", "mpe_cm", "moe_rad", "ra_mpjpe_cm", "mpvpe_cm", "w_mpjpe_cm", "pa_mpjpe_cm",
           "jitter_m_s3", "foot_skate_cm_s")


@pytest.fixture(scope="module")
def body_model():
    return load_body_model("standin")


@pytest.fixture(scope="module")
def truth(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene") / "phones"
    make_scene(SynthConfig(out=str(out), rig="phones", frames=FRAMES, seed=3))
    return load_result(out / "gt.npz")  # cam1, cam3 static; cam2, cam4 moving


def _copy(res: dict) -> dict:
    return {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in res.items()}


def _rot(aa) -> np.ndarray:
    return axis_angle_to_matrix(torch.as_tensor(np.asarray(aa, np.float64))).numpy()


def _ground_transform(res: dict, angle: float, shift_xy, body_model) -> dict:
    """The whole result moved by a rotation about +Z and a horizontal shift: x' = R x + t."""
    R = _rot([0.0, 0.0, angle])
    t = np.array([shift_xy[0], shift_xy[1], 0.0])
    out = _copy(res)
    out["joints"] = res["joints"] @ R.T + t
    out["keypoints3d"] = res["keypoints3d"] @ R.T + t
    R_root = R @ _rot(res["global_orient"])
    out["global_orient"] = matrix_to_axis_angle(torch.as_tensor(R_root)).numpy()
    j0 = body_model.rest_joints(torch.as_tensor(res["betas"], dtype=torch.float64))[0].double().numpy()
    out["transl"] = (res["transl"] + j0) @ R.T + t - j0  # docs/FORMATS.md section 1.3
    out["R_w2c"] = res["R_w2c"] @ R.T
    out["t_w2c"] = res["t_w2c"] - np.einsum("ctij,j->cti", out["R_w2c"], t)
    return out


def _evaluate(est, gt, body_model, **kw):
    return M.evaluate(est, M.match_truth(est, gt), body_model, **kw)


def _means(ev: dict) -> dict[str, float]:
    o = ev["overall"]
    return {k: o[k]["mean"] for k in METRICS} | {"scale": o["scale"]}


def _noisy(truth: dict, seed: int = 0) -> dict:
    """An estimate with errors everywhere (cameras, root, pose, shape), deterministic."""
    rng = np.random.default_rng(seed)
    est = _copy(truth)
    T = est["joints"].shape[0]
    est["joints"] = truth["joints"] + rng.normal(0, 0.02, truth["joints"].shape)
    est["global_orient"] = matrix_to_axis_angle(torch.as_tensor(
        _rot(truth["global_orient"]) @ _rot(rng.normal(0, 0.05, (T, 3))))).numpy()
    est["body_pose"] = truth["body_pose"] + rng.normal(0, 0.05, truth["body_pose"].shape)
    est["betas"] = truth["betas"] + rng.normal(0, 0.5, 10)
    C = len(truth["camera_names"])
    R_off = _rot(rng.normal(0, 0.05, (C, 1, 3)))
    est["R_w2c"] = R_off @ truth["R_w2c"]
    est["t_w2c"] = truth["t_w2c"] + rng.normal(0, 0.1, (C, 1, 3))
    return est


# ---------------------------------------------------------------------------------------------
def test_a_camera_rotation_offset_gives_that_mcoe(truth, body_model):
    est = _copy(truth)
    angles = np.array([0.05, 0.1, 0.2, 0.3])
    axes = np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]]) / np.array([1, 1, 1, np.sqrt(3)])[:, None]
    R_off = _rot(axes * angles[:, None])[:, None]  # (C, 1, 3, 3), about each camera's own axes
    est["R_w2c"] = R_off @ truth["R_w2c"]
    est["t_w2c"] = np.einsum("ctij,ctj->cti", np.broadcast_to(R_off, truth["R_w2c"].shape), truth["t_w2c"])  # same centres
    ev = _evaluate(est, truth, body_model)
    got = [ev["cameras"][n]["mcoe_rad"]["mean"] for n in ["cam1", "cam2", "cam3", "cam4"]]
    np.testing.assert_allclose(got, angles, atol=1e-5)
    assert ev["overall"]["mcoe_rad"]["mean"] == pytest.approx(angles.mean(), abs=1e-5)
    assert ev["overall"]["mcpe_cm"]["mean"] == pytest.approx(0.0, abs=1e-3)
    assert ev["overall"]["mpe_cm"]["mean"] == 0.0 and ev["overall"]["moe_rad"]["mean"] == 0.0
    # the pure function
    R = _rot([0.0, 0.0, 0.3])
    assert M.mcoe_rad(R @ R, R) == pytest.approx(0.3, abs=1e-9)


def test_a_known_camera_shift_gives_that_mcpe(truth, body_model):
    est = _copy(truth)
    d = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 0.3], [0.3, 0.0, 0.4]])  # metres, per camera
    est["t_w2c"] = truth["t_w2c"] - np.einsum("ctij,cj->cti", truth["R_w2c"], d)  # centre c + d
    ev = _evaluate(est, truth, body_model)
    got = [ev["cameras"][n]["mcpe_cm"]["mean"] for n in ["cam1", "cam2", "cam3", "cam4"]]
    np.testing.assert_allclose(got, [10.0, 20.0, 30.0, 50.0], atol=1e-3)
    assert ev["cameras"]["cam1"]["mcpe_cm"]["n"] == 1  # a static camera: one pose
    assert ev["cameras"]["cam2"]["mcpe_cm"]["n"] == FRAMES - M.SKIP_FRAMES
    assert ev["overall"]["mcpe_cm"]["mean"] == pytest.approx(27.5, abs=1e-3)
    assert ev["overall"]["mcoe_rad"]["mean"] == pytest.approx(0.0, abs=1e-6)
    assert ev["overall"]["mpe_cm"]["mean"] == 0.0


def test_a_known_body_shift_gives_that_mpe(truth, body_model):
    est = _copy(truth)
    est["joints"] = truth["joints"] + np.array([0.0, 0.0, 0.05])  # 5 cm too high: the ground is kept
    est["transl"] = truth["transl"] + np.array([0.0, 0.0, 0.05])
    ev = _evaluate(est, truth, body_model)
    assert ev["overall"]["mpe_cm"]["mean"] == pytest.approx(5.0, abs=1e-5)
    assert ev["overall"]["mpe_cm"]["std"] == pytest.approx(0.0, abs=1e-5)
    assert ev["overall"]["mcpe_cm"]["mean"] == pytest.approx(0.0, abs=1e-4)
    assert ev["overall"]["w_mpjpe_cm"]["mean"] == pytest.approx(0.0, abs=1e-4)  # a similarity absorbs it
    # a drift that starts at the first evaluated frame: 1 cm per frame along x, mean +- std over frames
    est = _copy(truth)
    n = FRAMES - M.SKIP_FRAMES
    drift = np.zeros((FRAMES, 1, 3))
    drift[M.SKIP_FRAMES:, 0, 0] = 0.01 * np.arange(n)
    est["joints"] = truth["joints"] + drift
    ev = _evaluate(est, truth, body_model)
    assert ev["overall"]["mpe_cm"]["mean"] == pytest.approx(np.arange(n).mean(), abs=1e-4)
    assert ev["overall"]["mpe_cm"]["std"] == pytest.approx(np.arange(n).std(), abs=1e-4)
    assert ev["overall"]["mpe_cm"]["n"] == n


def test_a_known_root_rotation_gives_that_moe(truth, body_model):
    est = _copy(truth)
    tilt = _rot([0.0, 0.0, 0.0])  # frame t0 keeps its orientation, later frames lean by 0.2 rad about x
    R_root = _rot(truth["global_orient"])
    lean = np.stack([tilt if t <= M.SKIP_FRAMES else _rot([0.2, 0.0, 0.0]) for t in range(FRAMES)])
    est["global_orient"] = matrix_to_axis_angle(torch.as_tensor(lean @ R_root)).numpy()
    ev = _evaluate(est, truth, body_model)
    n = FRAMES - M.SKIP_FRAMES
    assert ev["overall"]["moe_rad"]["mean"] == pytest.approx(0.2 * (n - 1) / n, abs=1e-5)


def test_a_pure_shape_change_moves_mpvpe_only(truth, body_model):
    est = _copy(truth)
    est["betas"] = truth["betas"] + np.array([1.0, 0, 0, -0.5, 0, 0, 0, 0, 0, 0])
    ev = _evaluate(est, truth, body_model)
    assert ev["overall"]["ra_mpjpe_cm"]["mean"] == 0.0 and ev["overall"]["ra_mpjpe_cm"]["std"] == 0.0
    direct = M.position_error_cm(M.rest_vertices(body_model, est["betas"]), M.rest_vertices(body_model, truth["betas"]))
    assert ev["overall"]["mpvpe_cm"]["mean"] == pytest.approx(direct.mean())
    assert ev["overall"]["mpvpe_cm"]["mean"] > 0.5
    assert ev["overall"]["mpvpe_cm"]["n"] == body_model.num_vertices  # std over vertices
    # and a pure pose change moves RA-MPJPE, not MPVPE
    est = _copy(truth)
    est["body_pose"] = truth["body_pose"].copy()
    est["body_pose"][:, 3 * 15:3 * 16] += np.array([0.0, 0.0, 0.5])  # left shoulder (joint 16)
    ev = _evaluate(est, truth, body_model)
    assert ev["overall"]["mpvpe_cm"]["mean"] == 0.0
    assert ev["overall"]["ra_mpjpe_cm"]["mean"] > 0.5


def test_ra_mpjpe_sets_root_and_shape_to_zero(truth, body_model):
    pose = truth["body_pose"][:3]
    j = M.root_aligned_joints(body_model, pose)
    rest_pelvis = body_model.rest_joints(torch.zeros(10))[0].double().numpy()
    np.testing.assert_allclose(j[:, 0], np.broadcast_to(rest_pelvis, (3, 3)), atol=1e-6)
    assert M.ra_mpjpe_cm(body_model, pose, pose).tolist() == [0.0, 0.0, 0.0]


def test_metrics_are_invariant_to_a_ground_plane_transform_of_the_estimate(truth, body_model):
    est = _noisy(truth)
    moved = _ground_transform(est, 2.1, (1.3, -4.0), body_model)
    assert np.abs(moved["joints"] - est["joints"]).max() > 1.0  # it did move
    a, b = _means(_evaluate(est, truth, body_model)), _means(_evaluate(moved, truth, body_model))
    assert a["mcpe_cm"] > 1 and a["moe_rad"] > 0.01 and a["mpe_cm"] > 0.5  # errors to be invariant
    for k in a:
        assert b[k] == pytest.approx(a[k], rel=1e-5, abs=1e-6), k
    # moving the truth instead changes nothing either
    c = _means(_evaluate(est, _ground_transform(truth, -0.4, (0.2, 0.5), body_model), body_model))
    for k in a:
        assert c[k] == pytest.approx(a[k], rel=1e-5, abs=1e-6), k


def test_skipped_frames_have_no_influence(truth, body_model):
    est = _noisy(truth, seed=1)
    k = 6

    def cut(res):
        out = _copy(res)
        for key in ("global_orient", "body_pose", "transl", "joints", "keypoints3d", "frame_ids"):
            out[key] = res[key][k:]
        for key in ("R_w2c", "t_w2c"):
            out[key] = res[key][:, k:]
        return out

    a = _means(_evaluate(est, truth, body_model, skip=k))
    b = _means(_evaluate(cut(est), cut(truth), body_model, skip=0))
    for key in a:
        assert b[key] == pytest.approx(a[key], rel=1e-6, abs=1e-9), key
    # wild errors in the skipped frames: the truth itself still scores 0
    bad = _copy(truth)
    bad["joints"][:M.SKIP_FRAMES] += np.array([3.0, -2.0, 1.0])
    bad["global_orient"][:M.SKIP_FRAMES] = 0.0
    ev = _evaluate(bad, truth, body_model)
    assert ev["frames"] == {"total": FRAMES, "skipped": 10, "evaluated": FRAMES - 10, "first_frame_id": 10}
    assert ev["overall"]["mpe_cm"]["mean"] == 0.0 and ev["overall"]["moe_rad"]["mean"] == 0.0
    assert ev["overall"]["w_mpjpe_cm"]["mean"] == pytest.approx(0.0, abs=1e-6)
    assert _evaluate(bad, truth, body_model, skip=0)["overall"]["mpe_cm"]["mean"] > 10


def test_cameras_without_truth_and_static_only(truth, body_model):
    est = _copy(truth)
    d = np.array([[0.1, 0, 0], [5.0, 0, 0], [0.3, 0, 0], [5.0, 0, 0]])  # moving cameras far off
    est["t_w2c"] = truth["t_w2c"] - np.einsum("ctij,cj->cti", truth["R_w2c"], d)
    gt = _copy(truth)
    gt["camera_known"] = np.array([True, False, True, True])  # cam2 has no truth (RICH's moving camera)
    ev = _evaluate(est, gt, body_model)
    assert ev["cameras"]["cam2"]["evaluated"] is False and ev["cameras"]["cam2"]["mcpe_cm"]["mean"] is None
    assert ev["overall"]["mcpe_cm"]["mean"] == pytest.approx((10 + 30 + 500) / 3, abs=1e-3)
    ev = _evaluate(est, gt, body_model, static_cameras_only=True)
    assert ev["overall"]["mcpe_cm"]["mean"] == pytest.approx(20.0, abs=1e-3)
    assert ev["overall"]["mcpe_cm"]["std"] == pytest.approx(10.0, abs=1e-3)  # over cameras
    assert ev["cameras"]["cam4"]["mcpe_cm"]["mean"] == pytest.approx(500.0, abs=1e-3)  # shown, not counted


def test_match_truth_takes_subsets_and_names_the_file_on_mismatch(truth, body_model):
    est = _copy(truth)
    for key in ("global_orient", "body_pose", "transl", "joints", "keypoints3d", "frame_ids"):
        est[key] = truth[key][4:20]
    keep = [3, 0]  # cam4, cam1
    for key in ("R_w2c", "t_w2c"):
        est[key] = truth[key][keep][:, 4:20]
    for key in ("camera_names", "moving", "K"):
        est[key] = truth[key][keep]
    gt = M.match_truth(est, truth, "r.npz", "g.npz")
    assert gt["camera_names"].tolist() == ["cam4", "cam1"] and gt["frame_ids"].tolist() == list(range(4, 20))
    ev = M.evaluate(est, gt, body_model, skip=2)
    assert ev["overall"]["mpe_cm"]["mean"] == 0.0 and ev["frames"]["first_frame_id"] == 6
    bad = _copy(est)
    bad["camera_names"] = np.array(["cam4", "phone"])
    with pytest.raises(InputError, match=r"r\.npz.*'phone'.*g\.npz"):
        M.match_truth(bad, truth, "r.npz", "g.npz")
    bad = _copy(est)
    bad["frame_ids"] = est["frame_ids"] + 100
    with pytest.raises(InputError, match=r"r\.npz.*frame id"):
        M.match_truth(bad, truth, "r.npz", "g.npz")
    with pytest.raises(InputError, match="nothing left to evaluate"):
        M.check_skip(16, 16, "r.npz")


def test_jitter_of_constant_velocity_is_zero_and_of_a_cubic_is_six_a():
    fps = 30.0
    t = np.arange(20) / fps
    start = np.random.default_rng(0).normal(size=(1, 22, 3))
    v = np.array([1.0, -0.5, 0.2])
    assert np.abs(M.jitter_m_s3(start + t[:, None, None] * v, fps)).max() < 1e-6
    a = np.array([0.5, -1.0, 2.0])
    cubic = start + (t ** 3)[:, None, None] * a + t[:, None, None] * v  # jerk 6a everywhere
    j = M.jitter_m_s3(cubic, fps)
    assert j.shape == (17,)
    np.testing.assert_allclose(j, 6 * np.linalg.norm(a), rtol=1e-6)
    assert M.mean_std(j)["mean"] == pytest.approx(6 * np.linalg.norm(a), rel=1e-6)
    assert M.jitter_m_s3(cubic[:3], fps).shape == (0,)


def _feet(T: int, left_xy, right_z, toe: float) -> np.ndarray:
    """(T, 22, 3) joints: everything at 1 m, the left foot joints at ``left_xy (T, 2)`` on the
    ground (toe joint at the toe rest height), the right foot at height ``right_z``."""
    j = np.ones((T, 22, 3))
    for idx, h in ((7, toe + 0.05), (10, toe)):  # left ankle, left toe
        j[:, idx, :2] = left_xy
        j[:, idx, 2] = h
    for idx in (8, 11):
        j[:, idx, 2] = right_z
    return j


def test_foot_skating_of_a_planted_foot_is_zero_and_of_a_slide_its_speed(body_model):
    fps, T = 30.0, 30
    toe = M.toe_rest_height(body_model, np.zeros(10))
    assert 0.0 < toe < 0.15
    planted = _feet(T, np.full((T, 2), 0.3), 0.5, toe)
    q = M.motion_quality(planted, fps, toe)
    assert q["foot_skate_cm_s"]["mean"] == 0.0 and q["foot_skate_cm_s"]["n"] == 2 * T
    assert q["foot_contact_fraction"] == pytest.approx(0.5)  # the right foot is in the air
    slide = _feet(T, np.stack([0.3 * np.arange(T) / fps, np.zeros(T)], -1), 0.5, toe)  # 0.3 m/s along x
    q = M.motion_quality(slide, fps, toe)
    assert q["foot_skate_cm_s"]["mean"] == pytest.approx(30.0) and q["foot_skate_cm_s"]["std"] == pytest.approx(0.0)
    swing = _feet(T, np.stack([1.5 * np.arange(T) / fps, np.zeros(T)], -1), 0.5, toe)  # too fast to be a contact
    q = M.motion_quality(swing, fps, toe)
    assert q["foot_skate_cm_s"]["n"] == 0 and q["foot_skate_cm_s"]["mean"] is None
    assert q["foot_contact_fraction"] == 0.0


def test_own_contacts_and_foot_height_in_contact():
    """A fit's own contact labels replace HuMoR's rule; the foot height is the soles' in those samples."""
    fps, T = 30.0, 30
    toe = 0.04
    planted = _feet(T, np.full((T, 2), 0.3), 0.5, toe)
    own = np.zeros((T, 4), bool)
    own[:10, 1] = True  # only the left toe, first 10 frames
    heights = np.full((T, 4), 0.02)
    q = M.motion_quality(planted, fps, toe, contacts=own, sole_heights=heights)
    assert q["foot_contact_fraction"] == pytest.approx(10 / (4 * T)) and q["foot_skate_cm_s"]["n"] == 10
    assert q["foot_height_in_contact_cm"]["mean"] == pytest.approx(2.0) and q["foot_height_in_contact_cm"]["n"] == 10
    assert M.motion_quality(planted, fps, toe)["foot_height_in_contact_cm"]["n"] == 0  # no sole heights given


def test_mean_std_ignores_non_finite_and_is_json_safe():
    assert M.mean_std([1.0, 3.0, np.nan]) == {"mean": 2.0, "std": 1.0, "n": 2}
    assert M.mean_std([]) == {"mean": None, "std": None, "n": 0}


def test_canonical_frame_puts_the_anchor_pelvis_over_the_origin_facing_y(truth):
    t0 = 10
    c = M.canonicalize(truth["joints"], M.root_rotations(truth["global_orient"]), truth["R_w2c"], truth["t_w2c"], t0)
    np.testing.assert_allclose(c.joints[t0, 0, :2], 0.0, atol=1e-9)
    assert c.joints[t0, 0, 2] == pytest.approx(truth["joints"][t0, 0, 2])  # heights are kept
    fwd = c.R_root[t0][:, 2]
    assert fwd[0] == pytest.approx(0.0, abs=1e-9) and fwd[1] > 0
    np.testing.assert_allclose(c.centers, M.camera_centers(c.R_w2c, truth["t_w2c"]
                                                           - np.einsum("ctij,j->cti", c.R_w2c, c.t)), atol=1e-9)


# ---------------------------------------------------------------------------------------------
# The motion-quality report (eval/motion_quality.py, benchmarks/motion_quality.py)
# ---------------------------------------------------------------------------------------------
def test_foot_pitch_error_known_values():
    T = 6
    h_true = np.zeros((T, 4))
    h_fit = np.zeros((T, 4))
    h_fit[:, 0], h_fit[:, 1] = 0.02, -0.01  # left heel 2 cm up, toe 1 cm down: 3 cm more pitch
    contact = np.zeros((T, 4), bool)
    contact[:4, 1] = True  # the left toe planted in 4 frames, the right never
    assert MQ.foot_pitch_err_cm(h_fit, h_true, contact) == pytest.approx(3.0)
    contact[:, 3] = True  # the right foot, pitched as the truth's, in all 6: median of 4 x 3 and 6 x 0
    assert MQ.foot_pitch_err_cm(h_fit, h_true, contact) == pytest.approx(0.0)
    assert np.isnan(MQ.foot_pitch_err_cm(h_fit, h_true, np.zeros((T, 4), bool)))


def test_motion_report_of_the_truth_is_the_truth(truth, body_model):
    r = MQ.motion_report(truth, truth, body_model)
    assert r["jerk_ratio"] == pytest.approx(1.0) and r["root_speed_ratio"] == pytest.approx(1.0)
    assert r["tilt_deg"] == pytest.approx(0.0, abs=1e-4) and r["w_mpjpe_cm"] == pytest.approx(0.0, abs=1e-4)
    assert r["skate_cm_s"] == pytest.approx(r["skate_true_cm_s"])
    assert r["contact_height_cm_median"] == pytest.approx(r["contact_height_true_cm_median"])
    assert r["foot_pitch_err_cm"] == pytest.approx(0.0, abs=1e-9)


def test_motion_report_reads_a_tilted_world_and_a_pitched_foot(truth, body_model):
    R = _rot([np.radians(2.0), 0.0, 0.0])  # the whole motion turned 2 deg about the world X
    rest_pelvis = body_model.rest_joints(torch.as_tensor(truth["betas"], dtype=body_model.v_template.dtype))[0]
    rest_pelvis = rest_pelvis.double().numpy()
    est = _copy(truth)
    est["joints"] = truth["joints"] @ R.T
    est["global_orient"] = matrix_to_axis_angle(torch.as_tensor(R @ _rot(truth["global_orient"]))).numpy()
    est["transl"] = (truth["transl"] + rest_pelvis) @ R.T - rest_pelvis  # the root pivots at its rest joint
    r = MQ.motion_report(est, truth, body_model)
    assert r["tilt_deg"] == pytest.approx(2.0, abs=0.01)
    assert r["w_mpjpe_cm"] == pytest.approx(0.0, abs=1e-3) and r["jerk_ratio"] == pytest.approx(1.0, abs=1e-6)

    pitched = _copy(truth)
    bp = pitched["body_pose"].reshape(len(truth["body_pose"]), -1, 3)  # a view of the copy
    tilt = _rot([np.radians(15.0), 0.0, 0.0])
    for a in (6, 7):  # the ankles (SMPL joints 7, 8): 15 deg more about their left-right axis
        bp[:, a] = matrix_to_axis_angle(torch.as_tensor(_rot(bp[:, a]) @ tilt)).numpy()
    pitched["body_pose"] = bp.reshape(truth["body_pose"].shape)
    err = MQ.motion_report(pitched, truth, body_model)["foot_pitch_err_cm"]
    assert err > 1.5
