"""The priors' evaluation pieces: rankings, corruptions, plausibility, denoising, PCA code."""

import math

import pytest
import torch

from smartmocap.body.model import load_body_model
from smartmocap.body.motion import features_to_positions, motion_features
from smartmocap.body.skeleton import JOINT_INDEX as JI
from smartmocap.geometry import rotations as rot
from smartmocap.geometry.canonical import canonicalize_motion
from smartmocap.priors import evaluate as ev


@pytest.fixture(scope="module")
def body_model():
    return load_body_model("standin")


@pytest.fixture(scope="module")
def clip(body_model):
    """A smooth random 90-frame world motion (Z up, walking off): joints (90, 22, 3), R (90, 22, 3, 3),
    and its parameters."""
    g = torch.Generator().manual_seed(0)
    n = 90
    t = torch.arange(n, dtype=torch.float32)[:, None, None] / 30.0
    freq = 0.3 + 0.7 * torch.rand(21, 3, generator=g)
    phase = 6 * torch.rand(21, 3, generator=g)
    body_pose = 0.3 * torch.sin(2 * math.pi * freq * t + phase)  # (n, 21, 3)
    up = rot.axis_angle_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0]))  # body Y up -> world Z up
    go = rot.rotation_about_z(0.4 + 0.5 * t[:, 0, 0]) @ up
    transl = torch.stack([0.7 * t[:, 0, 0] + 1.0, 0.2 * t[:, 0, 0] - 2.0, torch.full((n,), 0.9)], -1)
    out = body_model(torch.zeros(10), go, rot.axis_angle_to_matrix(body_pose), transl, return_vertices=False)
    return out.joints[:, :22].contiguous(), out.R_global[:, :22].contiguous(), (go, body_pose, transl)


# ---- rankings -------------------------------------------------------------------------------


def test_roc_auc_of_known_scores():
    assert ev.roc_auc(torch.tensor([0.0, 1.0, 2.0]), torch.tensor([3.0, 4.0])) == 1.0
    assert ev.roc_auc(torch.tensor([3.0, 4.0]), torch.tensor([0.0, 1.0, 2.0])) == 0.0
    assert ev.roc_auc(torch.tensor([1.0, 1.0]), torch.tensor([1.0, 1.0, 1.0])) == 0.5
    # the textbook example: labels (0, 0, 1, 1), scores (0.1, 0.4, 0.35, 0.8) -> 0.75
    assert ev.roc_auc(torch.tensor([0.1, 0.4]), torch.tensor([0.35, 0.8])) == pytest.approx(0.75)
    # non-finite scores are dropped; an empty side gives NaN
    assert ev.roc_auc(torch.tensor([0.1, float("nan")]), torch.tensor([0.35, float("inf"), 0.05])) == 0.5
    assert math.isnan(ev.roc_auc(torch.tensor([]), torch.tensor([1.0])))


def test_roc_auc_equals_the_pairwise_count_with_ties():
    g = torch.Generator().manual_seed(1)
    neg = torch.randint(0, 6, (40,), generator=g).double()
    pos = torch.randint(2, 9, (30,), generator=g).double()
    gt = (pos[:, None] > neg[None]).double() + 0.5 * (pos[:, None] == neg[None]).double()
    assert ev.roc_auc(neg, pos) == pytest.approx(float(gt.mean()), abs=1e-12)


def test_paired_share():
    assert ev.paired_share(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([2.0, 2.0, 1.0])) == pytest.approx(0.5)
    assert ev.paired_share(torch.tensor([1.0, 2.0, float("nan")]), torch.tensor([3.0, 5.0, 0.0])) == 1.0
    with pytest.raises(ValueError):
        ev.paired_share(torch.zeros(3), torch.zeros(2))


# ---- motion corruptions ---------------------------------------------------------------------


def test_jitter_is_gaussian_with_the_given_std_and_seeded(clip):
    J = clip[0]
    a = ev.jitter(J, 0.02, torch.Generator().manual_seed(3))
    b = ev.jitter(J, 0.02, torch.Generator().manual_seed(3))
    assert torch.equal(a, b)
    d = (a - J).reshape(-1)
    assert float(d.std()) == pytest.approx(0.02, rel=0.03)
    assert abs(float(d.mean())) < 0.001
    assert not torch.equal(ev.jitter(J, 0.02, torch.Generator().manual_seed(4)), a)


def test_slide_moves_every_joint_by_velocity_times_time(clip):
    J = clip[0][:31]
    v = torch.tensor([0.6, -0.8, 0.0])  # 1 m/s
    S = ev.slide(J, v)
    shift = S - J
    assert torch.allclose(shift[0], torch.zeros_like(shift[0]))
    assert torch.allclose(shift[30], v.expand(22, 3), atol=1e-6)  # one second later: 1 m
    assert torch.allclose(shift[..., 0, :].norm(dim=-1), torch.arange(31) / 30.0, atol=1e-6)
    # one velocity per window
    S2 = ev.slide(torch.stack([J, J]), torch.stack([v, -v]))
    assert torch.allclose(S2[1, 30] - J[30], -v.expand(22, 3), atol=1e-6)
    d = ev.horizontal_directions(100, torch.Generator().manual_seed(0))
    assert torch.allclose(d.norm(dim=-1), torch.ones(100)) and (d[:, 2] == 0).all()


def test_lift_and_freeze_and_speed_indices(clip):
    J, R = clip[0][:25], clip[1][:25]
    up = ev.lift(J, 0.10)
    assert torch.allclose(up - J, torch.tensor([0.0, 0.0, 0.10]).expand(25, 22, 3), atol=1e-6)
    down = ev.lift(J, -0.05)
    assert torch.allclose((down - J)[..., 2], torch.full((25, 22), -0.05), atol=1e-6)
    F = ev.freeze(J, 7, 10, time_dim=-3)
    FR = ev.freeze(R, 7, 10, time_dim=-4)
    for k in range(7, 17):  # ten frames holding frame 7
        assert torch.equal(F[k], J[7]) and torch.equal(FR[k], R[7])
    assert torch.equal(F[:7], J[:7]) and torch.equal(F[17:], J[17:])  # then the motion as it was
    assert ev.freeze_indices(25, 7, 10).tolist() == list(range(7)) + [7] * 10 + list(range(17, 25))
    with pytest.raises(ValueError):
        ev.freeze_indices(25, 20, 10)
    assert ev.speed_indices(4, 25, 3).tolist() == [4 + 3 * k for k in range(25)]


def test_clip_windows_real_and_corrupted_features(clip):
    J, R, _ = clip
    starts = torch.tensor([0, 5, 60])
    x, kept = ev.clip_windows(J, R, starts)
    assert x.shape == (3, 25, 22, 9) and kept.all()
    j1, R1, _ = canonicalize_motion(J[5:30], R[5:30])
    assert torch.allclose(x[1], motion_features(R1, j1), atol=1e-6)
    p = features_to_positions(x)
    # floating / sunk: every joint exactly 10 cm higher / 5 cm lower in the canonical window too
    xf, _ = ev.clip_windows(J, R, starts, corruption="float")
    assert torch.allclose(features_to_positions(xf) - p, torch.tensor([0.0, 0.0, 0.10]).expand_as(p), atol=1e-5)
    assert torch.equal(xf[..., :6], x[..., :6])
    xs, _ = ev.clip_windows(J, R, starts, corruption="sink")
    assert torch.allclose(features_to_positions(xs)[..., 2] - p[..., 2], torch.full(p.shape[:-1], -0.05), atol=1e-5)
    # slide: the root drifts 1 m/s away from where it was, horizontally
    xl, _ = ev.clip_windows(J, R, starts, corruption="slide", generator=torch.Generator().manual_seed(0))
    drift = features_to_positions(xl)[..., 0, :] - p[..., 0, :]
    assert torch.allclose(drift.norm(dim=-1), (torch.arange(25) / 30.0).expand(3, 25), atol=1e-5)
    assert torch.allclose(drift[..., 2], torch.zeros(3, 25), atol=1e-6)
    # freeze: frames 7..16 show frame 7
    xz, _ = ev.clip_windows(J, R, starts, corruption="freeze")
    for k in range(7, 17):
        assert torch.allclose(xz[:, k], x[:, 7], atol=1e-6)
    assert torch.allclose(xz[:, 17:], x[:, 17:], atol=1e-6)
    # jitter: positions only
    xj, _ = ev.clip_windows(J, R, starts, corruption="jitter", generator=torch.Generator().manual_seed(0))
    assert torch.allclose(xj[..., :6], x[..., :6], atol=1e-6)
    assert float((features_to_positions(xj) - p).std()) > 0.015


def test_clip_windows_three_times_too_fast(clip):
    J, R, _ = clip
    xq, kept = ev.clip_windows(J, R, torch.tensor([0, 10, 40]), corruption="fast")
    assert kept.all()
    idx = ev.speed_indices(10, 25, 3)
    j, Rc, _ = canonicalize_motion(J[idx], R[idx])
    assert torch.allclose(xq[1], motion_features(Rc, j), atol=1e-6)
    # start 40 does not fit (40 + 72 > 89): the last start that fits, 90 - 73 = 17
    idx = ev.speed_indices(17, 25, 3)
    j, Rc, _ = canonicalize_motion(J[idx], R[idx])
    assert torch.allclose(xq[2], motion_features(Rc, j), atol=1e-6)
    # a clip shorter than 73 frames has no 3x window
    x0, kept0 = ev.clip_windows(J[:72], R[:72], torch.tensor([0, 5]), corruption="fast")
    assert x0.shape[0] == 0 and not kept0.any()
    with pytest.raises(ValueError):
        ev.clip_windows(J, R, torch.tensor([0]), corruption="jitter")  # needs a generator


# ---- pose corruptions -----------------------------------------------------------------------


def _posed(body_model, body_pose):
    eye = torch.eye(3)
    return body_model(torch.zeros(10), eye, rot.axis_angle_to_matrix(body_pose), torch.zeros(3),
                      return_vertices=False).joints


def _angle_deg(a, b):
    return math.degrees(math.acos(float((a @ b) / (a.norm() * b.norm()))))


@pytest.mark.parametrize("side", ["left", "right"])
def test_flexion_axes_and_hyperextension(body_model, side):
    """Body frame Y up, facing +Z: a flexed knee puts the ankle behind (-Z), a flexed elbow the
    wrist in front (+Z); hyperextension 30 deg bends the other way by exactly 30 deg."""
    hip, knee, ankle = JI[f"{side}_hip"], JI[f"{side}_knee"], JI[f"{side}_ankle"]
    elbow, wrist = JI[f"{side}_elbow"], JI[f"{side}_wrist"]
    rest = _posed(body_model, torch.zeros(21, 3))
    flex = torch.zeros(21, 3)
    flex[knee - 1] = 0.5 * torch.tensor(ev.FLEX_AXIS[f"{side}_knee"])
    flex[elbow - 1] = 0.5 * torch.tensor(ev.FLEX_AXIS[f"{side}_elbow"])
    j = _posed(body_model, flex)
    assert float(j[ankle, 2] - rest[ankle, 2]) < -0.1  # ankle swings backwards
    assert float(j[wrist, 2] - rest[wrist, 2]) > 0.05  # wrist swings forwards
    bp = ev.hyperextend(ev.hyperextend(torch.zeros(21, 3), f"{side}_knee"), f"{side}_elbow")
    h = _posed(body_model, bp)
    assert float(h[ankle, 2] - h[knee, 2]) > 0.1  # shin points forwards: bent backwards
    assert float(h[wrist, 2] - h[elbow, 2]) < -0.05  # forearm points backwards
    # the bone turns by 30 deg from the rest pose (a hair less: the stand-in's shin is 0.7 deg off
    # the plane normal to the knee's axis); the rest knee is flexed ~7 deg, so the leg ends ~23 deg
    # past straight
    assert _angle_deg(rest[ankle] - rest[knee], h[ankle] - h[knee]) == pytest.approx(30.0, abs=0.02)
    assert _angle_deg(rest[wrist] - rest[elbow], h[wrist] - h[elbow]) == pytest.approx(30.0, abs=0.02)
    assert _angle_deg(rest[knee] - rest[hip], h[ankle] - h[knee]) == pytest.approx(22.9, abs=0.5)
    # other joints untouched
    bp2 = ev.hyperextend(_poses_random(), f"{side}_knee")
    base = _poses_random()
    changed = (bp2 != base).any(-1)
    assert changed.nonzero().reshape(-1).tolist() == [knee - 1]


def _poses_random():
    return 0.3 * torch.randn(21, 3, generator=torch.Generator().manual_seed(5))


def test_random_joint_rotation_changes_exactly_one_joint():
    bp = 0.3 * torch.randn(50, 21, 3, generator=torch.Generator().manual_seed(0))
    out, joint = ev.random_joint_rotation(bp, torch.Generator().manual_seed(1))
    changed = (out != bp).any(-1)  # (50, 21)
    assert (changed.sum(-1) == 1).all()
    assert torch.equal(changed.float().argmax(-1), joint)
    assert len(set(joint.tolist())) > 10  # spread over the joints
    out2, joint2 = ev.random_joint_rotation(bp, torch.Generator().manual_seed(1))
    assert torch.equal(out, out2) and torch.equal(joint, joint2)


# ---- plausibility ---------------------------------------------------------------------------


def _standing(body_model, n=25):
    up = rot.axis_angle_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0]))
    out = body_model(torch.zeros(10), up.expand(n, 3, 3), torch.eye(3).expand(n, 21, 3, 3),
                     torch.tensor([0.0, 0.0, 1.0]).expand(n, 3), return_vertices=False)
    return motion_features(out.R_global[:, :22], out.joints[:, :22])


def test_plausibility_of_a_still_and_a_skating_body(body_model):
    x = _standing(body_model)[None]  # (1, 25, 22, 9)
    levels = ev.foot_levels(x)
    still = ev.plausibility(x, levels)
    assert still["skate_cm_s"] == pytest.approx(0.0, abs=1e-6)
    assert still["accel_m_s2"] == pytest.approx(0.0, abs=1e-5)
    assert still["bone_spread_cm"] == pytest.approx(0.0, abs=1e-5)
    assert still["foot_contact_pct"] == pytest.approx(100.0)  # each foot joint at its own level
    assert still["penetration_frames_pct"] == 0.0 and still["root_travel_cm"] == pytest.approx(0.0, abs=1e-5)
    # the same body gliding at 1 m/s: feet in contact skate at 100 cm/s, root travels 80 cm
    p = ev.slide(features_to_positions(x), torch.tensor([1.0, 0.0, 0.0]))
    moving = ev.plausibility(torch.cat([x[..., :6], p], -1), levels)
    assert moving["skate_cm_s"] == pytest.approx(100.0, rel=1e-4)
    assert moving["root_travel_cm"] == pytest.approx(80.0, rel=1e-4)
    assert moving["accel_m_s2"] == pytest.approx(0.0, abs=1e-3)
    # sunk 5 cm: every frame penetrates by 5 cm
    sunk = ev.plausibility(torch.cat([x[..., :6], ev.lift(features_to_positions(x), -0.05)], -1), levels)
    assert sunk["penetration_frames_pct"] == pytest.approx(100.0)
    assert sunk["penetration_depth_cm"] == pytest.approx(5.0, abs=1e-3)
    # jittered bones change length
    pj = ev.jitter(features_to_positions(x), 0.01, torch.Generator().manual_seed(0))
    assert ev.plausibility(torch.cat([x[..., :6], pj], -1), levels)["bone_spread_cm"] > 0.5
    assert ev.bone_lengths(features_to_positions(x)).shape == (1, 25, 21)


# ---- denoising ------------------------------------------------------------------------------


def test_denoise_features_balances_data_and_prior(clip):
    J, R, _ = clip
    x_true, _ = ev.clip_windows(J, R, torch.tensor([0, 30]))
    p_true = features_to_positions(x_true)
    x_noisy = torch.cat([x_true[..., :6], ev.jitter(p_true, 0.03, torch.Generator().manual_seed(0))], -1)

    def energy(x):  # a toy prior that knows the truth: squared distance, per window
        return ((features_to_positions(x) - p_true) ** 2).sum((-1, -2, -3))

    w = torch.tensor([0.0, 1.0 / 0.03 ** 2])  # window 0: data only; window 1: prior as strong as the data
    r = ev.denoise_features(x_noisy, energy, w, sigma=0.03, steps=300, lr=0.003)
    assert torch.allclose(r.joints[0], features_to_positions(x_noisy)[0], atol=1e-6)  # nothing pulls it
    # the optimum of |p - p_noisy|^2 / s^2 + |p - p_true|^2 / s^2 is halfway between
    half = 0.5 * (features_to_positions(x_noisy)[1] + p_true[1])
    assert float((r.joints[1] - half).norm(dim=-1).mean()) < 0.002
    assert r.loss.shape == (300,) and float(r.loss[-1]) < float(r.loss[0])
    err = ev.mpjpe_cm(r.joints, p_true)
    assert float(err[1]) < 0.6 * float(err[0])


def test_denoise_parameters_recovers_the_motion_without_prior(body_model, clip):
    _, _, (go, body_pose, transl) = clip
    sl = slice(0, 25)
    go, bp, tr = go[sl][None], rot.axis_angle_to_matrix(body_pose[sl])[None], transl[sl][None]
    target = body_model(torch.zeros(10), go, bp, tr, return_vertices=False).joints[..., :22, :]
    start_tr = tr + torch.tensor([0.05, -0.03, 0.02])  # root off by 6 cm
    r = ev.denoise_parameters(body_model, go, bp, start_tr, target, lambda x: x.sum((-1, -2, -3)) * 0.0, 0.0,
                              steps=150, lr=0.005)
    assert r.joints.shape == (1, 25, 22, 3) and r.features.shape == (1, 25, 22, 9)
    assert float(ev.mpjpe_cm(r.joints, target)) < 0.5  # from 6.2 cm
    # the features the prior sees are the canonical window of the posed joints
    R_w = body_model(torch.zeros(10), go, bp, tr, return_vertices=False).R_global[..., :22, :, :]
    j_can, _, _ = canonicalize_motion(r.joints, R_w)  # the root's heading hardly moved
    assert torch.allclose(features_to_positions(r.features), j_can, atol=2e-3)


# ---- PCA code -------------------------------------------------------------------------------


def test_pca_code_reconstructs_its_subspace_and_whitens():
    g = torch.Generator().manual_seed(0)
    basis = torch.randn(5, 25 * 198, generator=g, dtype=torch.float64)
    scale = torch.tensor([5.0, 3, 2, 1, 0.5], dtype=torch.float64)
    codes = torch.randn(400, 5, generator=g, dtype=torch.float64) * scale
    x = (codes @ basis).reshape(400, 25, 22, 9).float() + 1.0
    pca = ev.PCACode.fit(x, 5)
    assert pca.components.shape == (5, 4950) and pca.variances.shape == (5,)
    assert float((pca.reconstruct(x) - x).abs().max()) < 1e-3
    assert float(pca.energy(x, "rec").max()) < 1e-8
    # whitened: mean c^2 / var = (W - 1) / W with the unbiased variance
    assert float(pca.energy(x, "code").mean()) == pytest.approx(399 / 400, rel=1e-4)
    off = x + 0.5 * torch.randn(x.shape, generator=g)
    assert float(pca.energy(off, "rec").mean()) > 1e-3
    e = pca.energy(x[:6].reshape(2, 3, 25, 22, 9), "rec_code")
    assert e.shape == (2, 3)
    assert torch.allclose(e.reshape(6), pca.energy(x[:6], "rec") + pca.energy(x[:6], "code"))
    with pytest.raises(ValueError):
        pca.energy(x, "nope")
    # the first k directions of a bigger fit are the fit with k components (up to sign)
    three = ev.PCACode.fit(x, 3)
    assert torch.allclose((pca.truncated(3).components * three.components).sum(-1).abs(), torch.ones(3), atol=1e-4)
    assert torch.allclose(pca.truncated(3).variances, three.variances, rtol=1e-4)
