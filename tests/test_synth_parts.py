"""Built-in motion, AMASS-layout loading, camera rigs and the detector noise model."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from smartmocap.data.amass import AmassClip, resample_clip
from smartmocap.errors import InputError
from smartmocap.geometry import rotations as rot
from smartmocap.synth.motion import (
    Motion,
    builtin_motion,
    canonicalize_motion_params,
    ground_motion,
    load_amass_motion,
    motion_from_clip,
    pose_body,
)
from smartmocap.synth.noise import NoiseConfig, detector_noise, image_mask
from smartmocap.synth.rigs import RIGS, low_pass, make_rig, smooth_noise


@pytest.fixture(scope="module")
def body_model():
    from smartmocap.body.model import load_body_model

    return load_body_model("standin")


def _mat(aa: np.ndarray) -> np.ndarray:
    return rot.axis_angle_to_matrix(torch.as_tensor(aa, dtype=torch.float64)).numpy()


# ---------------------------------------------------------------------------------------------
# motion
def test_builtin_motion_shapes_heading_and_turn():
    m = builtin_motion(150, 30.0, turn_deg=150.0)
    assert m.global_orient.shape == (150, 3) and m.body_pose.shape == (150, 63)
    assert m.transl.shape == (150, 3) and m.betas.shape == (10,) and not m.betas.any()
    R = _mat(m.global_orient)
    # frame 0: body up (its +Y) is world +Z, body forward (+Z) is world +Y (up to the gait's sway)
    assert np.degrees(np.arccos(R[0, :, 1] @ [0, 0, 1])) < 3.0
    assert np.degrees(np.arccos(R[0, :, 2] @ [0, 1, 0])) < 3.0
    # it turns ~150 degrees to its left over the clip (heading from the forward axis on the ground)
    f0, f1 = R[0, :2, 2], R[-1, :2, 2]
    turn = math.degrees(math.atan2(f0[0] * f1[1] - f0[1] * f1[0], f0 @ f1))
    assert 140.0 < turn < 160.0
    # walking speed: path length over duration
    speed = np.linalg.norm(np.diff(m.transl[:, :2], axis=0), axis=-1).sum() / (149 / 30.0)
    assert 1.0 < speed < 1.25


def test_builtin_motion_gait_alternates(body_model):
    m = ground_motion(builtin_motion(60, 30.0), body_model, per_frame=True)
    J = pose_body(body_model, m, return_vertices=False).joints.numpy()
    fwd = _mat(m.global_orient)[:, :, 2]  # body forward in the world
    lead = ((J[:, 7] - J[:, 8]) * fwd).sum(-1)  # left ankle ahead of the right ankle (m)
    assert lead.max() > 0.4 and lead.min() < -0.4  # steps with both legs
    arm = ((J[:, 20] - J[:, 21]) * fwd).sum(-1)  # left wrist ahead of right wrist
    assert np.corrcoef(lead, arm)[0, 1] < -0.8  # arms swing opposite to the legs
    assert (J[:, 20, 2] < J[:, 16, 2] - 0.3).all()  # arms down, not a T-pose
    V = pose_body(body_model, m, return_vertices=True).vertices.numpy()
    np.testing.assert_allclose(V[..., 2].min(-1), 0.0, atol=1e-5)  # feet on the ground every frame


def test_builtin_motion_seeded_variation():
    a = builtin_motion(30, 30.0, rng=np.random.default_rng(3))
    b = builtin_motion(30, 30.0, rng=np.random.default_rng(3))
    c = builtin_motion(30, 30.0, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(a.body_pose, b.body_pose)
    assert not np.allclose(a.body_pose, c.body_pose)


def test_canonicalize_moves_motion_into_ground_frame(body_model):
    ref = builtin_motion(40, 30.0)
    moved = builtin_motion(40, 30.0, start_xy=(3.0, -2.0), heading0=1.0)
    can, R, t = canonicalize_motion_params(moved, body_model)
    J_ref = pose_body(body_model, ref, False).joints.numpy()
    J_moved = pose_body(body_model, moved, False).joints.numpy()
    J_can = pose_body(body_model, can, False).joints.numpy()
    # the same rigid motion applies to the posed joints as to the parameters
    np.testing.assert_allclose(J_can, J_moved @ R.T + t, atol=1e-4)
    np.testing.assert_allclose(J_can[0, 0, :2], 0.0, atol=1e-5)
    assert abs(np.linalg.det(R) - 1) < 1e-9 and abs(R[2, 2] - 1) < 1e-9 and t[2] == 0
    # and undoes the start pose: canonical motion == the same walk started at the origin facing +Y
    ref_can, _, _ = canonicalize_motion_params(ref, body_model)
    np.testing.assert_allclose(J_can, pose_body(body_model, ref_can, False).joints.numpy(), atol=1e-4)
    assert np.abs(J_ref[0, 0, :2]).max() < 0.3


def _clip(m: Motion) -> AmassClip:
    poses = np.zeros((m.num_frames, 72))
    poses[:, :3], poses[:, 3:66] = m.global_orient, m.body_pose
    return AmassClip(poses, m.transl, m.betas, "neutral", m.fps)


def resample_motion(m: Motion, fps: float) -> Motion:
    """Synth's resampling is data.amass.resample_clip on the motion as a clip."""
    return motion_from_clip(resample_clip(_clip(m), fps))


def test_resample_motion_exact_on_shared_frames():
    m = builtin_motion(31, 30.0)
    up = resample_motion(m, 60.0)
    assert up.num_frames == 61 and up.fps == 60.0
    np.testing.assert_allclose(_mat(up.body_pose[::2].reshape(-1, 3)), _mat(m.body_pose.reshape(-1, 3)), atol=1e-9)
    np.testing.assert_allclose(up.transl[::2], m.transl, atol=1e-12)
    # midpoints lie between their neighbours
    mid = up.transl[1::2]
    np.testing.assert_allclose(mid, 0.5 * (m.transl[:-1] + m.transl[1:]), atol=1e-12)
    down = resample_motion(up, 30.0)
    np.testing.assert_allclose(down.transl, m.transl, atol=1e-12)


def _write_amass(path, n=60, rate=60.0, width=156, drop=None, **over):
    m = builtin_motion(n, rate)
    poses = np.zeros((n, width))
    poses[:, :3] = m.global_orient
    poses[:, 3:66] = m.body_pose
    data = {"poses": poses, "trans": m.transl + [0, 0, 0.9], "betas": np.linspace(0, 0.1, 16),
            "mocap_framerate": np.array(rate), "gender": np.array("neutral")}
    data.update(over)
    if drop:
        data.pop(drop)
    np.savez(path, **data)
    return m


def test_load_amass_resamples_and_pads(tmp_path):
    src = _write_amass(tmp_path / "clip.npz", n=60, rate=60.0)
    m = load_amass_motion(tmp_path / "clip.npz", fps=30.0)
    assert m.num_frames == 30 and m.fps == 30.0
    np.testing.assert_allclose(m.transl, src.transl[::2] + [0, 0, 0.9], atol=1e-9)
    np.testing.assert_allclose(m.betas, np.linspace(0, 0.1, 16)[:10])
    _write_amass(tmp_path / "smpl.npz", n=10, rate=30.0, width=72, betas=np.array([0.5]))
    m2 = load_amass_motion(tmp_path / "smpl.npz", fps=30.0)
    assert m2.num_frames == 10 and m2.betas[0] == 0.5 and not m2.betas[1:].any()


@pytest.mark.parametrize("kwargs, message", [
    ({"drop": "mocap_framerate"}, "missing key(s) ['mocap_framerate']"),
    ({"drop": "poses"}, "missing key(s) ['poses']"),
    ({"mocap_framerate": np.array(0.0)}, "frame rate must be positive (got 0.0)"),
    ({"trans": np.zeros((5, 3))}, "'trans' has shape (5, 3); expected (20, 3)"),
    ({"poses": np.zeros((20, 10))}, "'poses' has shape (20, 10); expected (N, 156) SMPL+H or (N, 72) SMPL"),
    ({"betas": np.array([np.nan])}, "NaN in 'betas'"),
])
def test_load_amass_bad_input(tmp_path, kwargs, message):
    p = tmp_path / "bad.npz"
    _write_amass(p, n=20, rate=30.0, **kwargs)
    with pytest.raises(InputError) as e:
        load_amass_motion(p, fps=30.0)
    assert message in str(e.value) and "bad.npz" in str(e.value)


def test_load_amass_not_npz(tmp_path):
    p = tmp_path / "x.npz"
    p.write_text("hello")
    with pytest.raises(InputError, match="cannot read as .npz"):
        load_amass_motion(p)


# ---------------------------------------------------------------------------------------------
# rigs
def _pelvis(T=90):
    m = builtin_motion(T, 30.0)
    p = m.transl.copy()
    p[:, 2] = 0.9
    return p


EXPECTED = {"static-ring": (4, 0), "rich": (8, 1), "phones": (4, 2), "drones": (2, 2),
            "mono-static": (1, 0), "mono-moving": (1, 1)}


@pytest.mark.parametrize("name", RIGS)
def test_rig_layout_and_motion(name):
    pelvis = _pelvis()
    rig = make_rig(name, pelvis, 30.0, np.random.default_rng(0))
    n, n_moving = EXPECTED[name]
    C, T = n, len(pelvis)
    assert rig.R_w2c.shape == (C, T, 3, 3) and rig.t_w2c.shape == (C, T, 3) and rig.K.shape == (C, 3, 3)
    assert int(rig.moving.sum()) == n_moving and len(rig.names) == C == len(set(rig.names))
    np.testing.assert_allclose(np.swapaxes(rig.R_w2c, -1, -2) @ rig.R_w2c, np.broadcast_to(np.eye(3), rig.R_w2c.shape), atol=1e-9)
    assert (np.linalg.det(rig.R_w2c) > 0).all()
    centers = rig.centers_w
    for c in range(C):
        if rig.moving[c]:  # really moves: position and orientation change smoothly
            assert np.linalg.norm(centers[c] - centers[c, :1], axis=-1).max() > 0.2
            assert np.abs(rig.R_w2c[c] - rig.R_w2c[c, :1]).max() > 1e-2
            step = np.linalg.norm(np.diff(centers[c], axis=0), axis=-1)
            assert step.max() < 6.0 / 30.0  # < 6 m/s: no jumps
        else:  # static: bit-identical pose in every frame
            assert (rig.R_w2c[c] == rig.R_w2c[c, :1]).all() and (rig.t_w2c[c] == rig.t_w2c[c, :1]).all()
        # every camera looks roughly at the subject: pelvis in front, near the optical axis
        p_c = np.einsum("tij,tj->ti", rig.R_w2c[c], pelvis) + rig.t_w2c[c]
        assert (p_c[:, 2] > 1.0).all()
        assert np.degrees(np.arctan2(np.linalg.norm(p_c[:, :2], axis=-1), p_c[:, 2])).max() < 30.0
        assert centers[c, :, 2].min() > 0.5  # above the ground
    again = make_rig(name, pelvis, 30.0, np.random.default_rng(0))
    assert (again.R_w2c == rig.R_w2c).all() and (again.t_w2c == rig.t_w2c).all()


def test_rig_specifics():
    pelvis = _pelvis()
    drones = make_rig("drones", pelvis, 30.0, np.random.default_rng(1))
    assert drones.centers_w[:, :, 2].min() > 3.5  # from above
    hover, orbit = drones.centers_w
    assert np.linalg.norm(hover - hover.mean(0), axis=-1).max() < 1.5  # drifts, stays near its station
    rel = orbit[:, :2] - low_pass(pelvis, 30.0, 1.5)[:, :2]
    az = np.unwrap(np.arctan2(rel[:, 1], rel[:, 0]))
    assert abs(az[-1] - az[0]) > math.radians(25)  # orbits (>= 12 deg/s over 3 s)
    ring = make_rig("static-ring", pelvis, 30.0, np.random.default_rng(1), num_cameras=6)
    assert len(ring.names) == 6
    az = np.sort(np.arctan2(*(ring.centers_w[:, 0, :2] - pelvis[:, :2].mean(0)).T[::-1]))
    gaps = np.diff(np.concatenate([az, az[:1] + 2 * np.pi]))
    assert gaps.min() > math.radians(40)  # spread around the subject
    phones = make_rig("phones", pelvis, 30.0, np.random.default_rng(1))
    assert (phones.image_size == [1920, 1080]).all()
    with pytest.raises(ValueError, match="unknown rig 'nope'"):
        make_rig("nope", pelvis, 30.0, np.random.default_rng(0))


def test_smooth_noise_rms_and_low_pass():
    x = smooth_noise(np.random.default_rng(0), 3000, 30.0, 2, 0.05, (0.2, 1.0))
    assert x.shape == (3000, 2) and 0.03 < np.sqrt((x ** 2).mean()) < 0.08
    y = low_pass(np.arange(10.0)[:, None], 30.0, 0.1)  # window 3: a linear ramp is unchanged inside
    np.testing.assert_allclose(y[1:-1, 0], np.arange(1.0, 9.0))


# ---------------------------------------------------------------------------------------------
# noise
def _clean(C=2, T=200, K=25, seed=0):
    rng = np.random.default_rng(seed)
    uv = rng.uniform([100, 100], [1800, 1000], size=(C, T, K, 2))
    view = rng.random((C, T, K)) > 0.2
    return uv, view


def test_noise_zero_is_exact_and_invisible_is_zero():
    uv, view = _clean()
    det = detector_noise(uv, view, NoiseConfig(0.0, 0.0, 0.0), np.random.default_rng(0))
    obs = det.kp2d_obs
    assert obs.dtype == np.float32 and obs.shape == uv.shape[:-1] + (3,)
    np.testing.assert_array_equal(obs[view][:, :2], uv[view].astype(np.float32))
    assert (obs[view][:, 2] >= 0.3).all() and (obs[view][:, 2] <= 1.0).all()
    assert np.median(obs[view][:, 2]) > 0.7  # mostly confident, like a detector
    assert (obs[~view] == 0).all()
    assert not det.dropped.any() and not det.outlier.any()


def test_noise_scaled_by_confidence_drops_and_outliers():
    uv, view = _clean(T=400)
    cfg = NoiseConfig(noise_px=3.0, drop=0.1, outliers=0.05)
    det = detector_noise(uv, view, cfg, np.random.default_rng(1))
    obs = det.kp2d_obs
    assert 0.08 < det.dropped[view].mean() < 0.12 and not det.dropped[~view].any()
    assert (obs[det.dropped] == 0).all()
    kept = view & ~det.dropped
    assert 0.04 < det.outlier[kept].mean() < 0.06 and not (det.outlier & ~kept).any()
    normal = kept & ~det.outlier
    np.testing.assert_allclose(det.sigma_px[normal], 3.0 / obs[normal][:, 2], rtol=1e-5)
    z = (obs[normal][:, :2] - uv[normal]) / det.sigma_px[normal][:, None]
    assert abs(z.std() - 1.0) < 0.03 and abs(z.mean()) < 0.03 and np.abs(z).max() < 6.0
    shift = np.linalg.norm(obs[det.outlier][:, :2] - uv[det.outlier], axis=-1)
    assert shift.min() >= 50.0 - 1e-3 and shift.max() <= 200.0 + 1e-3
    conf_out = obs[det.outlier][:, 2]
    assert conf_out.min() >= 0.3 and conf_out.max() <= 0.7


def test_noise_config_validation():
    uv, view = _clean(T=2)
    for bad in (NoiseConfig(noise_px=-1.0), NoiseConfig(drop=1.0), NoiseConfig(outliers=-0.1)):
        with pytest.raises(ValueError):
            detector_noise(uv, view, bad, np.random.default_rng(0))


def test_image_mask():
    kp = np.array([[[[10.0, 10.0], [-1.0, 5.0], [1919.4, 1079.4], [1919.6, 5.0], [np.nan, 1.0], [5.0, 5.0]]]])
    depth = np.array([[[2.0, 2.0, 2.0, 2.0, 2.0, -1.0]]])
    m = image_mask(kp, depth, np.array([[1920, 1080]]))
    assert m.tolist() == [[[True, False, True, False, False, False]]]


def test_face_hidden_back_and_profile():
    from smartmocap.io.formats import get_format
    from smartmocap.synth.noise import face_hidden

    names = get_format("COCO_17").names
    kp = np.zeros((1, 17, 3))
    head = {"nose": [0, 0.1, 1.6], "left_eye": [-0.03, 0.09, 1.63], "right_eye": [0.03, 0.09, 1.63],
            "left_ear": [-0.07, 0.0, 1.6], "right_ear": [0.07, 0.0, 1.6]}  # facing +Y, left on -X
    for n, p in head.items():
        kp[0, names.index(n)] = p
    cams = np.array([[[0, 5.0, 1.6]], [[0, -5.0, 1.6]], [[-5.0, 0, 1.6]]])  # front, behind, left side
    h = face_hidden(kp, names, cams)
    idx = {n: names.index(n) for n in head}
    assert not h[0, 0].any()  # frontal: everything seen
    assert h[1, 0, [idx["nose"], idx["left_eye"], idx["right_eye"]]].all()  # back of the head
    assert not h[1, 0, [idx["left_ear"], idx["right_ear"]]].any()
    assert h[2, 0, idx["right_ear"]] and not h[2, 0, idx["left_ear"]] and not h[2, 0, idx["nose"]]  # profile
    assert not h[:, :, [names.index("left_hip")]].any()


def test_real_noise_model_scales_with_the_body_and_has_limb_gross_errors():
    from smartmocap.io.formats import get_format
    from smartmocap.synth.noise import REAL_SIGMA_REL, NoiseConfig, detector_noise

    fmt = get_format("BODY_25")
    C, T, K = 2, 400, fmt.num_keypoints
    rng = np.random.default_rng(0)
    height = np.array([200.0, 800.0])  # px: a far and a near camera
    ys = np.linspace(0.0, 1.0, K)
    clean = np.zeros((C, T, K, 2))
    clean[..., 0] = 500.0
    clean[..., 1] = 100.0 + ys[None, None, :] * height[:, None, None]
    in_view = np.ones((C, T, K), bool)
    det = detector_noise(clean, in_view, NoiseConfig(model="real", drop=0.0, outliers=0.0), rng, names=fmt.names)
    err = np.linalg.norm(det.kp2d_obs[..., :2] - clean, axis=-1) / height[:, None, None]  # body heights
    nose, wrist = fmt.index("nose"), fmt.index("right_wrist")
    med = np.median(err[..., nose])
    assert 0.7 * 1.18 * REAL_SIGMA_REL < med < 1.5 * 1.18 * REAL_SIGMA_REL  # same relative size on both cameras
    assert np.allclose(np.median(err[0, :, nose]), np.median(err[1, :, nose]), rtol=0.3)
    assert not det.outlier[..., nose].any()  # the face has no gross errors
    assert 0.2 < det.outlier[..., wrist].mean() < 0.45  # the wrists do (0.33)
    assert np.percentile(err[..., wrist], 90) > 4 * np.percentile(err[..., nose], 90)
    with pytest.raises(ValueError, match="names"):
        detector_noise(clean, in_view, NoiseConfig(model="real"), rng)
    with pytest.raises(ValueError, match="model"):
        NoiseConfig(model="laplace").validate()


def test_left_right_swaps_come_in_runs_and_exchange_the_sides():
    from smartmocap.io.formats import get_format, side_permutation
    from smartmocap.synth.noise import SWAP_FRAMES

    fmt = get_format("BODY_25")
    C, T, K = 3, 600, fmt.num_keypoints
    clean = np.zeros((C, T, K, 2))
    clean[..., 0] = np.arange(K)[None, None, :] * 10.0  # each keypoint at its own x
    in_view = np.ones((C, T, K), bool)
    base = NoiseConfig(noise_px=0.0, drop=0.0, outliers=0.0)
    plain = detector_noise(clean, in_view, base, np.random.default_rng(0), names=fmt.names)
    assert plain.swapped is None
    cfg = NoiseConfig(noise_px=0.0, drop=0.0, outliers=0.0, swaps=0.02)
    det = detector_noise(clean, in_view, cfg, np.random.default_rng(0), names=fmt.names)
    # the draws before the swaps are the same: unswapped frames equal the plain detections
    sw = det.swapped
    assert sw.shape == (C, T) and 0.05 < sw.mean() < 0.4
    assert np.array_equal(det.kp2d_obs[~sw], plain.kp2d_obs[~sw])
    pairs = [(i, j) for i, j in enumerate(side_permutation(fmt.names)) if fmt.names[i].startswith("left_") and j != i]
    la, ra = fmt.index("left_knee"), fmt.index("right_knee")
    assert (la, ra) in pairs and len(pairs) == 11  # BODY_25: shoulders to small toes, eyes and ears
    assert np.array_equal(det.kp2d_obs[sw][:, la], plain.kp2d_obs[sw][:, ra])
    assert np.array_equal(det.kp2d_obs[sw][:, fmt.index("nose")], plain.kp2d_obs[sw][:, fmt.index("nose")])
    # runs, not single frames: every run at least SWAP_FRAMES[0] long (except at the sequence's end)
    for c in range(C):
        edges = np.diff(np.r_[0, sw[c].astype(int), 0])
        starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
        lengths = (ends - starts)[ends < T]
        assert lengths.min() >= SWAP_FRAMES[0]
    with pytest.raises(ValueError, match="swaps"):
        NoiseConfig(swaps=1.5).validate()
    with pytest.raises(ValueError, match="names"):
        detector_noise(clean, in_view, cfg, np.random.default_rng(0))
