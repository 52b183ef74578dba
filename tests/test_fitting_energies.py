import math
from dataclasses import replace

import pytest
import torch

from smartmocap.fitting.energies import (
    TERM_NAMES,
    EnergyWeights,
    betas_prior,
    camera_ground_penetration,
    camera_smoothness,
    ground_penetration,
    joint_smoothness,
    motion_prior,
    pose_prior,
    pose_prior_from_pose,
    reprojection,
    total_energy,
)
from smartmocap.geometry.rotations import axis_angle_to_matrix

D = torch.float64


def _gen(seed):
    return torch.Generator().manual_seed(seed)


def _kp(shape=(2, 5, 4), seed=0):
    """Observed keypoints, predictions near them and confidences, shapes (C, T, K, 2), (C, T, K)."""
    g = _gen(seed)
    obs = torch.rand(shape + (2,), generator=g, dtype=D) * 1000
    pred = obs + torch.randn(shape + (2,), generator=g, dtype=D) * 5
    conf = torch.rand(shape, generator=g, dtype=D) * 0.9 + 0.1
    return pred, obs, conf


def _finite_grad(fn, *xs):
    xs = [x.clone().requires_grad_(True) for x in xs]
    out = fn(*xs)
    out.sum().backward()
    assert torch.isfinite(out).all()
    for x in xs:
        assert x.grad is not None and torch.isfinite(x.grad).all()
    return out, [x.grad for x in xs]


# ---------------------------------------------------------------------------------------------
# reprojection
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("robust", ["l2", "gm"])
def test_reprojection_zero_at_truth(robust):
    _, obs, conf = _kp()
    e = reprojection(obs.clone(), obs, conf, robust=robust)
    assert e.shape == () and e.item() == 0.0


def test_reprojection_known_value_l2_and_gm():
    obs = torch.zeros(1, 1, 2, 2, dtype=D)
    pred = obs.clone()
    pred[0, 0, 0] = torch.tensor([3.0, 0.0], dtype=D)  # one 3-px residual
    conf = torch.tensor([[[0.5, 0.0]]], dtype=D)  # second point missing: one observation
    assert reprojection(pred, obs, conf, robust="l2").item() == pytest.approx(0.5 * 9.0, rel=1e-14)
    s2 = 100.0 ** 2
    assert reprojection(pred, obs, conf, robust="gm", sigma_px=100.0).item() == pytest.approx(0.5 * s2 * 9 / (9 + s2), rel=1e-14)
    # two observations: the same residual now averages over 2
    conf2 = torch.tensor([[[0.5, 1.0]]], dtype=D)
    assert reprojection(pred, obs, conf2, robust="l2").item() == pytest.approx(0.5 * 9.0 / 2, rel=1e-14)
    # keypoint weights multiply; a zero-weight keypoint is not an observation
    kw = torch.tensor([2.0, 0.0], dtype=D)
    assert reprojection(pred, obs, conf2, kw, robust="l2").item() == pytest.approx(2 * 0.5 * 9.0, rel=1e-14)


@pytest.mark.parametrize("robust", ["l2", "gm"])
def test_reprojection_independent_of_copies_over_cameras_and_frames(robust):
    pred, obs, conf = _kp()
    e = reprojection(pred, obs, conf, robust=robust)
    e_c = reprojection(torch.cat([pred, pred], 0), torch.cat([obs, obs], 0), torch.cat([conf, conf], 0), robust=robust)
    e_t = reprojection(torch.cat([pred, pred], 1), torch.cat([obs, obs], 1), torch.cat([conf, conf], 1), robust=robust)
    assert torch.allclose(e_c, e, rtol=1e-13) and torch.allclose(e_t, e, rtol=1e-13)
    # adding unobserved frames (conf 0, garbage predictions) changes nothing either
    junk = torch.full_like(pred, float("nan"))
    e_m = reprojection(torch.cat([pred, junk], 1), torch.cat([obs, junk], 1), torch.cat([conf, torch.zeros_like(conf)], 1),
                       robust=robust)
    assert torch.allclose(e_m, e, rtol=1e-13)


@pytest.mark.parametrize("robust", ["l2", "gm"])
def test_reprojection_masked_points_nan_predictions_finite_value_and_gradient(robust):
    pred, obs, conf = _kp()
    conf = conf.clone()
    conf[0, 1, 2] = 0.0
    conf[1, 3, 0] = 0.0
    conf[1, 4, 1] = float("nan")
    pred = pred.clone()
    pred[0, 1, 2] = float("nan")
    pred[1, 3, 0] = float("inf")
    pred[1, 4, 1, 0] = float("-inf")
    obs = obs.clone()
    obs[1, 3, 0] = float("nan")  # missing detections are often NaN too
    depth = torch.rand(conf.shape, generator=_gen(3), dtype=D) + 1
    depth[0, 1, 2] = float("nan")
    e, (g,) = _finite_grad(lambda p: reprojection(p, obs, conf, robust=robust, depth=depth), pred)
    assert (g[0, 1, 2] == 0).all() and (g[1, 3, 0] == 0).all() and (g[1, 4, 1] == 0).all()
    # the masked points contribute exactly nothing
    keep = conf.nan_to_num(0.0) > 0
    clean = reprojection(torch.where(keep[..., None], pred, obs), obs.nan_to_num(0.0), conf.nan_to_num(0.0), robust=robust)
    assert torch.allclose(e, clean, rtol=1e-14)


def test_reprojection_no_observation_is_zero_with_finite_gradient():
    pred, obs, conf = _kp()
    e, _ = _finite_grad(lambda p: reprojection(p, obs, torch.zeros_like(conf)), pred)
    assert e.item() == 0.0


def test_reprojection_gm_bounded_l2_grows():
    obs = torch.zeros(1, 1, 1, 2, dtype=D)
    conf = torch.ones(1, 1, 1, dtype=D)
    s2 = 100.0 ** 2
    prev_l2 = 0.0
    for r in (10.0, 1e3, 1e6):
        pred = torch.tensor([[[[r, 0.0]]]], dtype=D)
        gm = reprojection(pred, obs, conf, robust="gm", sigma_px=100.0).item()
        l2 = reprojection(pred, obs, conf, robust="l2").item()
        assert gm < s2 and l2 == pytest.approx(r * r) and l2 > prev_l2
        prev_l2 = l2
    assert reprojection(torch.tensor([[[[1e30, 0.0]]]], dtype=D), obs, conf, robust="gm", sigma_px=100.0).item() <= s2
    # float32, residual large enough that r^2 * sigma^2 would overflow: still finite, gradient finite
    pred = torch.tensor([[[[1e18, 0.0]]]], dtype=torch.float32)
    e, (g,) = _finite_grad(lambda p: reprojection(p, obs.float(), conf.float(), robust="gm", sigma_px=100.0), pred)
    assert e.item() == pytest.approx(s2, rel=1e-5)
    # the GM gradient of an outlier is small, the l2 one grows with the residual
    p = torch.tensor([[[[1e4, 0.0]]]], dtype=D)
    _, (g_gm,) = _finite_grad(lambda q: reprojection(q, obs, conf, robust="gm", sigma_px=100.0), p)
    _, (g_l2,) = _finite_grad(lambda q: reprojection(q, obs, conf, robust="l2"), p)
    assert g_gm.abs().max() < 1.0 < g_l2.abs().max()


def test_reprojection_behind_camera_penalty():
    obs = torch.zeros(1, 1, 2, 2, dtype=D)
    conf = torch.ones(1, 1, 2, dtype=D)
    pred = torch.tensor([[[[1e9, float("nan")], [2.0, 0.0]]]], dtype=D)  # first point's pixels meaningless
    depth = torch.tensor([[[-0.5, 2.0]]], dtype=D, requires_grad=True)
    s2 = 100.0 ** 2
    e = reprojection(pred, obs, conf, robust="gm", sigma_px=100.0, depth=depth)
    expect = (s2 * (1 + 1e-3 + 0.5) + s2 * 4 / (4 + s2)) / 2
    assert e.item() == pytest.approx(expect, rel=1e-12)
    e.backward()
    assert torch.isfinite(depth.grad).all() and depth.grad[0, 0, 0] < 0  # moving forward lowers it
    # behind costs at least what any point in front can cost under GM
    in_front = reprojection(torch.tensor([[[[1e9, 0.0]]]], dtype=D), obs[..., :1, :], conf[..., :1], robust="gm",
                            depth=torch.tensor([[[2.0]]], dtype=D))
    behind = reprojection(torch.tensor([[[[0.0, 0.0]]]], dtype=D), obs[..., :1, :], conf[..., :1], robust="gm",
                          depth=torch.tensor([[[0.0]]], dtype=D))
    assert behind.item() >= in_front.item()
    # a custom penalty, with l2
    e = reprojection(pred, obs, conf, robust="l2", depth=depth.detach(), behind_penalty=7.0)
    assert e.item() == pytest.approx((7.0 * (1 + 1e-3 + 0.5) + 4.0) / 2, rel=1e-12)


@pytest.mark.parametrize("robust", ["l2", "gm"])
def test_reprojection_batch_equals_stacked_singles(robust):
    a, b = _kp(seed=1), _kp(seed=2)
    b[2][0, 0] = 0.0  # different observation counts per problem
    kw = torch.tensor([1.0, 0.5, 2.0, 1.0], dtype=D)
    depth = [torch.rand(a[2].shape, generator=_gen(s), dtype=D) - 0.1 for s in (4, 5)]
    batch = reprojection(torch.stack([a[0], b[0]]), torch.stack([a[1], b[1]]), torch.stack([a[2], b[2]]), kw,
                         robust=robust, depth=torch.stack(depth))
    singles = torch.stack([reprojection(*x, kw, robust=robust, depth=d) for x, d in zip((a, b), depth)])
    assert batch.shape == (2,) and torch.allclose(batch, singles, rtol=1e-13)


def test_reprojection_bad_arguments():
    pred, obs, conf = _kp()
    with pytest.raises(ValueError, match="robust"):
        reprojection(pred, obs, conf, robust="huber")
    with pytest.raises(ValueError, match="keypoint_weights"):
        reprojection(pred, obs, conf, torch.ones(3, dtype=D))
    with pytest.raises(ValueError, match="sigma"):
        reprojection(pred, obs, conf, sigma_px=0.0)


# ---------------------------------------------------------------------------------------------
# priors
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def walk():
    """Joints and global rotations (T, 22, ...) of the built-in walk posed by the stand-in body."""
    from smartmocap.body.model import load_body_model
    from smartmocap.synth.motion import builtin_motion, ground_motion, motion_tensors

    body = load_body_model("standin")
    motion = ground_motion(builtin_motion(60), body, per_frame=True)
    _, go, bp, tr = motion_tensors(motion)
    with torch.no_grad():
        out = body(torch.zeros(10), go, bp, tr, return_vertices=False)
    return body, (go, bp, tr), out.joints[:, :22].contiguous(), out.R_global[:, :22].contiguous()


def _windows(joints, R, starts, size=25):
    """Canonical windows (W, 25, 22, 9) the way the prior's training windows are made."""
    from smartmocap.body.motion import motion_features
    from smartmocap.geometry.canonical import canonicalize_motion

    idx = torch.tensor(starts)[:, None] + torch.arange(size)
    j, r, _ = canonicalize_motion(joints[idx], R[idx])
    return motion_features(r, j)


@pytest.fixture(scope="module")
def motion_model():
    from smartmocap.priors import load_default_motion_prior

    return load_default_motion_prior()


def test_windows_match_smpl_motion_features(walk):
    from smartmocap.body.motion import smpl_motion_features

    body, (go, bp, tr), joints, R = walk
    x = _windows(joints, R, [7])
    ref = smpl_motion_features(body, go[7:32], bp[7:32], tr[7:32])
    assert torch.allclose(x[0], ref, atol=1e-5)


def test_motion_prior_real_below_jittered_and_batches(walk, motion_model):
    _, _, joints, R = walk
    starts = [0, 10, 20, 30]
    real = _windows(joints, R, starts)
    noisy_joints = joints + 0.03 * torch.randn(joints.shape, generator=_gen(0))
    jit = _windows(noisy_joints, R, starts)
    e_real, e_jit = motion_prior(real, motion_model), motion_prior(jit, motion_model)
    assert e_real.shape == () and e_real < e_jit
    # the mean over windows of motion_energy
    from smartmocap.priors.energy import motion_energy

    assert torch.allclose(e_real, motion_energy(real, motion_model).mean(), rtol=1e-6)
    assert torch.allclose(motion_prior(real, motion_model, "mu2"), motion_energy(real, motion_model, "mu2").mean(), rtol=1e-6)
    # flat features, batch dims
    assert torch.allclose(motion_prior(real.reshape(4, 25, 198), motion_model), e_real, rtol=1e-6)
    batch = motion_prior(torch.stack([real, jit]), motion_model)
    assert batch.shape == (2,) and torch.allclose(batch, torch.stack([e_real, e_jit]), rtol=1e-5)
    # gradient w.r.t. the joints through the canonicalization
    e, (gj, gR) = _finite_grad(lambda j, r: motion_prior(_windows(j, r, starts), motion_model), joints, R)
    assert gj.abs().sum() > 0


def test_motion_prior_needs_a_window_axis(motion_model):
    with pytest.raises(ValueError, match="window axis"):
        motion_prior(torch.zeros(25, 22, 9), motion_model)


def test_pose_prior_latent():
    z = torch.zeros(2, 3, 5, 32, dtype=D)
    assert (pose_prior(z) == 0).all() and pose_prior(z).shape == (2, 3)
    z = torch.zeros(4, 32, dtype=D)
    z[1, :2] = torch.tensor([3.0, 4.0], dtype=D)  # ||z_1||^2 = 25, other frames 0
    assert pose_prior(z, normalize=False).item() == pytest.approx(25 / 4)
    assert pose_prior(z).item() == pytest.approx(25 / 4 / 32)
    zb = torch.randn(2, 6, 32, generator=_gen(0), dtype=D)
    assert torch.allclose(pose_prior(zb), torch.stack([pose_prior(zb[0]), pose_prior(zb[1])]))
    _finite_grad(pose_prior, zb)


def test_pose_prior_from_pose_matches_pose_energy_and_is_safe_at_identity():
    from smartmocap.priors import load_default_pose_prior
    from smartmocap.priors.energy import pose_energy

    model = load_default_pose_prior().double()
    aa = 0.3 * torch.randn(2, 4, 21, 3, generator=_gen(1), dtype=D)
    ref = pose_energy(aa, model, "mu2").mean(-1)
    assert torch.allclose(pose_prior_from_pose(aa, model), ref, rtol=1e-10)
    assert torch.allclose(pose_prior_from_pose(aa.reshape(2, 4, 63), model), ref, rtol=1e-10)
    assert torch.allclose(pose_prior_from_pose(axis_angle_to_matrix(aa), model), ref, rtol=1e-8)
    assert torch.allclose(pose_prior_from_pose(aa, model, "rec"), pose_energy(aa, model, "rec").mean(-1), rtol=1e-10)
    # mu2 is the latent prior of the encoder mean
    assert torch.allclose(pose_prior_from_pose(aa, model), pose_prior(model.mu(aa)), rtol=1e-10)
    # finite gradients for matrices at the identity (rest pose) and at a 180-degree rotation
    R = torch.eye(3, dtype=D).expand(1, 3, 21, 3, 3).clone()
    R[0, 1, 4] = axis_angle_to_matrix(torch.tensor([math.pi, 0.0, 0.0], dtype=D))
    _finite_grad(lambda r: pose_prior_from_pose(r, model), R)
    _finite_grad(lambda a: pose_prior_from_pose(a, model), torch.zeros(3, 21, 3, dtype=D))
    with pytest.raises(ValueError):
        pose_prior_from_pose(torch.zeros(3, 21, 4, dtype=D), model)


def test_betas_prior():
    b = torch.zeros(3, 10, dtype=D)
    assert (betas_prior(b) == 0).all()
    b[1, :2] = torch.tensor([1.0, 2.0], dtype=D)
    assert betas_prior(b).tolist() == [0.0, 5.0, 0.0]
    _finite_grad(betas_prior, b)


# ---------------------------------------------------------------------------------------------
# smoothness
# ---------------------------------------------------------------------------------------------
def test_joint_smoothness_values():
    T, J = 5, 2
    still = torch.rand(1, J, 3, generator=_gen(0), dtype=D).expand(T, J, 3)
    assert joint_smoothness(still).item() == 0 and joint_smoothness(still, order=2).item() == 0
    # constant velocity v: first order gives |v|^2, second order 0
    v = torch.tensor([0.03, 0.04, 0.0], dtype=D)
    lin = still + torch.arange(T, dtype=D)[:, None, None] * v
    assert joint_smoothness(lin).item() == pytest.approx(0.0025, rel=1e-12)
    assert joint_smoothness(lin, order=2).item() == pytest.approx(0.0, abs=1e-28)
    # one joint jumps by 0.1 m at frame 2: first differences 0.1 twice over (T-1) * J = 8 slots
    jump = still.clone()
    jump[2, 0, 2] += 0.1
    assert joint_smoothness(jump).item() == pytest.approx(2 * 0.01 / 8, rel=1e-12)
    # second differences 0.1, -0.2, 0.1 over (T-2) * J = 6 slots
    assert joint_smoothness(jump, order=2).item() == pytest.approx((0.01 + 0.04 + 0.01) / 6, rel=1e-12)
    # copies over time do not change the mean much; T <= order gives 0
    assert joint_smoothness(still[:1]).item() == 0 and joint_smoothness(still[:2], order=2).item() == 0
    with pytest.raises(ValueError, match="order"):
        joint_smoothness(still, order=3)


def test_joint_smoothness_batch_and_gradient():
    x = torch.randn(2, 3, 7, 22, 3, generator=_gen(2), dtype=D)
    for order in (1, 2):
        e = joint_smoothness(x, order)
        assert e.shape == (2, 3)
        assert torch.allclose(e[1, 2], joint_smoothness(x[1, 2], order))
        _finite_grad(lambda j, o=order: joint_smoothness(j, o), x)


def _cams(C=3, T=6, seed=0):
    g = _gen(seed)
    aa = 0.2 * torch.randn(C, T, 3, generator=g, dtype=D)
    return axis_angle_to_matrix(aa), torch.randn(C, T, 3, generator=g, dtype=D)


def test_camera_smoothness_static_cameras_contribute_zero():
    R, c = _cams()
    none = torch.zeros(3, dtype=torch.bool)
    o, p = camera_smoothness(R, c, none)
    assert o.item() == 0 and p.item() == 0
    # static cameras have one pose: a repeated one gives 0 even when marked moving
    Rs, cs = R[:, :1].expand_as(R), c[:, :1].expand_as(c)
    o, p = camera_smoothness(Rs, cs, torch.ones(3, dtype=torch.bool))
    assert o.item() == 0 and p.item() == 0


def test_camera_smoothness_values():
    C, T = 2, 3
    R = torch.eye(3, dtype=D).expand(C, T, 3, 3).clone()
    c = torch.zeros(C, T, 3, dtype=D)
    # camera 1 (moving) turns by theta about z between frames 0 and 1, moves 0.1 m between 1 and 2
    th = 0.3
    R[1, 1:] = axis_angle_to_matrix(torch.tensor([0.0, 0.0, th], dtype=D))
    c[1, 2, 0] = 0.1
    # camera 0 (static) would add a lot if it counted
    c[0, 1, 2] = 5.0
    moving = torch.tensor([False, True])
    o, p = camera_smoothness(R, c, moving)
    chordal = 2 * (2 - 2 * math.cos(th))  # ||Rz(th) - I||_F^2 = 4 (1 - cos th)
    assert o.item() == pytest.approx(chordal / (C * (T - 1)), rel=1e-12)
    assert p.item() == pytest.approx(0.01 / (C * (T - 1)), rel=1e-12)
    # 6D: first two rows of R_w2c
    o6, _ = camera_smoothness(R, c, moving, rotation="6d")
    d = axis_angle_to_matrix(torch.tensor([0.0, 0.0, th], dtype=D))[:2] - torch.eye(3, dtype=D)[:2]
    assert o6.item() == pytest.approx((d * d).sum().item() / (C * (T - 1)), rel=1e-12)
    # chordal distance is the same for the transposed (camera-to-world) rotations
    o_t, _ = camera_smoothness(R.transpose(-1, -2), c, moving)
    assert torch.allclose(o_t, o)
    # a single frame: no differences
    o1, p1 = camera_smoothness(R[:, :1], c[:, :1], moving)
    assert o1.item() == 0 and p1.item() == 0
    with pytest.raises(ValueError, match="moving"):
        camera_smoothness(R, c, torch.tensor([True, False, True]))


def test_camera_smoothness_batch_and_gradient():
    (Ra, ca), (Rb, cb) = _cams(seed=1), _cams(seed=2)
    moving = torch.tensor([True, False, True])
    o, p = camera_smoothness(torch.stack([Ra, Rb]), torch.stack([ca, cb]), moving)
    sa, sb = camera_smoothness(Ra, ca, moving), camera_smoothness(Rb, cb, moving)
    assert o.shape == (2,) and torch.allclose(o, torch.stack([sa[0], sb[0]])) and torch.allclose(p, torch.stack([sa[1], sb[1]]))
    _finite_grad(lambda r, c: sum(camera_smoothness(r, c, moving)), Ra, ca)
    # per-problem moving masks (..., C)
    mb = torch.tensor([[True, False, True], [False, False, False]])
    o, p = camera_smoothness(torch.stack([Ra, Rb]), torch.stack([ca, cb]), mb)
    assert torch.allclose(o, torch.stack([sa[0], torch.zeros((), dtype=D)]))


# ---------------------------------------------------------------------------------------------
# ground
# ---------------------------------------------------------------------------------------------
def test_ground_penetration_values():
    T, P = 4, 3
    pts = torch.rand(T, P, 3, generator=_gen(0), dtype=D) + 0.01  # all above the ground
    assert ground_penetration(pts).item() == 0
    pts[1, 2, 2] = -0.05  # 5 cm below at one point of one frame
    assert ground_penetration(pts).item() == pytest.approx(0.0025 / (T * P), rel=1e-12)
    assert ground_penetration(pts, power=1).item() == pytest.approx(0.05 / (T * P), rel=1e-12)
    # a margin raises the level
    flat = torch.zeros(T, P, 3, dtype=D)
    assert ground_penetration(flat, margin=0.02).item() == pytest.approx(0.0004, rel=1e-12)
    e, (g,) = _finite_grad(ground_penetration, pts)
    assert g[1, 2, 2] < 0 and (g[0] == 0).all()  # only the point below is pushed up
    b = torch.stack([pts, pts.abs()])
    assert torch.allclose(ground_penetration(b), torch.stack([ground_penetration(pts), ground_penetration(pts.abs())]))


def test_camera_ground_penetration_values():
    C, T = 2, 3
    c = torch.ones(C, T, 3, dtype=D)
    assert camera_ground_penetration(c).item() == 0
    c[1, :, 2] = -0.5  # one camera half a metre underground in every frame
    assert camera_ground_penetration(c).item() == pytest.approx(0.25 / 2, rel=1e-12)
    assert camera_ground_penetration(c, min_height=1.5).item() == pytest.approx((0.25 * 3 + 4 * 3) / 6, rel=1e-12)
    _finite_grad(camera_ground_penetration, c)
    b = torch.stack([c, c.abs()])
    assert camera_ground_penetration(b).shape == (2,) and camera_ground_penetration(b)[1].item() == 0


# ---------------------------------------------------------------------------------------------
# weights and total
# ---------------------------------------------------------------------------------------------
def test_energy_weights_defaults_are_the_authors():
    w = EnergyWeights()
    assert w.as_dict() == {"2d": 1.0, "motion": 10.0, "pose": 10.0, "betas": 100.0, "joint_smooth": 1.0,
                           "joint_accel": 0.0, "rot_accel": 0.0, "joint_target": 0.0, "pose_res": 0.0, "cam_orient_smooth": 1.0,
                           "cam_pos_smooth": 1e5, "ground": 1e4,
                           "cam_ground": 1e4, "contact_height": 0.0, "contact_slide": 0.0}  # the terms not in the paper: 0
    assert set(w.as_dict()) == set(TERM_NAMES)
    assert [EnergyWeights.authors_phase(p).w_joint_smooth for p in "abc"] == [1.0, 1.0, 0.5]
    assert EnergyWeights.authors_phase("c", w_2d=2.0).w_2d == 2.0
    with pytest.raises(ValueError):
        EnergyWeights(w_2d=-1.0)
    with pytest.raises(ValueError):
        EnergyWeights(w_ground=float("nan"))
    with pytest.raises(ValueError, match="phase"):
        EnergyWeights.authors_phase("d")


def test_total_energy_combines_and_skips():
    terms = {"2d": torch.tensor([1.0, 2.0]), "betas": torch.tensor([0.5, 0.0]),
             "ground": torch.tensor([float("nan"), float("nan")]), "motion": None}
    w = replace(EnergyWeights(), w_ground=0.0)
    total, weighted = total_energy(terms, w)
    assert set(weighted) == {"2d", "betas"}
    assert torch.allclose(total, torch.tensor([1.0 + 50.0, 2.0]))
    assert torch.allclose(weighted["betas"], torch.tensor([50.0, 0.0]))
    # broadcasting of per-problem and scalar terms
    total, _ = total_energy({"2d": torch.tensor([1.0, 2.0]), "pose": torch.tensor(0.1)}, EnergyWeights())
    assert torch.allclose(total, torch.tensor([2.0, 3.0]))
    # nothing to add
    total, weighted = total_energy({"ground": torch.ones(3)}, w)
    assert weighted == {} and total.shape == (3,) and (total == 0).all()
    with pytest.raises(ValueError, match="unknown"):
        total_energy({"reproj": torch.ones(())}, EnergyWeights())


def test_total_energy_gradient_end_to_end():
    """Every term together on a batch of 2 problems: finite gradients, the batch is the stack of singles."""
    pred, obs, conf = _kp((2, 6, 5), seed=4)
    pred2, obs2, conf2 = _kp((2, 6, 5), seed=5)
    P = torch.stack([pred, pred2]).requires_grad_(True)
    joints = torch.randn(2, 6, 22, 3, generator=_gen(6), dtype=D).requires_grad_(True)
    R, c = _cams(2, 6, seed=7)
    Rb = torch.stack([R, R]).requires_grad_(True)
    cb = torch.stack([c, c + 0.1]).requires_grad_(True)
    z = torch.randn(2, 6, 32, generator=_gen(8), dtype=D).requires_grad_(True)
    betas = torch.randn(2, 10, generator=_gen(9), dtype=D).requires_grad_(True)
    moving = torch.tensor([True, False])

    def terms(i=None):
        sl = (lambda x: x) if i is None else (lambda x: x[i])
        o, p = camera_smoothness(sl(Rb), sl(cb), moving)
        return {"2d": reprojection(sl(P), sl(torch.stack([obs, obs2])), sl(torch.stack([conf, conf2]))),
                "pose": pose_prior(sl(z)), "betas": betas_prior(sl(betas)), "joint_smooth": joint_smoothness(sl(joints)),
                "cam_orient_smooth": o, "cam_pos_smooth": p, "ground": ground_penetration(sl(joints)),
                "cam_ground": camera_ground_penetration(sl(cb))}

    total, weighted = total_energy(terms(), EnergyWeights())
    assert total.shape == (2,) and set(weighted) == set(terms())
    singles = torch.stack([total_energy(terms(i), EnergyWeights())[0] for i in range(2)])
    assert torch.allclose(total, singles, rtol=1e-12)
    total.sum().backward()
    for x in (P, joints, Rb, cb, z, betas):
        assert torch.isfinite(x.grad).all()
