"""Foot contacts, the ground plane and levelling (fitting/ground.py), and the contact energies."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from smartmocap.body.model import load_body_model
from smartmocap.data.amass import sole_vertices
from smartmocap.fitting import energies as E
from smartmocap.fitting.ground import (
    GroundConfig,
    contact_labels,
    estimate_ground,
    fit_ground_plane,
    joint_speed,
    level_state,
    level_transform,
    plane_height,
)
from smartmocap.fitting.state import State
from smartmocap.geometry.rotations import axis_angle_to_matrix

f64 = torch.float64


def _walk_feet(T=90, fps=30.0, plane=(0.0, 0.0, 0.0), rest=(0.08, 0.04, 0.08, 0.04)):
    """Four contact joints of a stylized walk along +Y: each foot planted half the time (stepping
    0.6 m), lifted 10 cm in its swing; soles on ``z = a x + b y + c``."""
    a, b, c = plane
    t = np.arange(T)
    feet = np.zeros((T, 4, 3))
    for side, x0, phase in ((0, -0.1, 0), (1, 0.1, 15)):
        k = (t + phase) // 30  # step index
        u = ((t + phase) % 30) / 30.0
        swing = u >= 0.5
        y = 0.6 * k + np.where(swing, 0.6 * (u - 0.5) * 2, 0.0)
        lift = np.where(swing, 0.1 * np.sin(np.pi * (u - 0.5) * 2), 0.0)
        for j, dy in ((2 * side, 0.0), (2 * side + 1, 0.15)):
            feet[:, j, 0] = x0
            feet[:, j, 1] = y + dy
            feet[:, j, 2] = a * x0 + b * (y + dy) + c + rest[j] + lift
    return torch.tensor(feet, dtype=f64), torch.tensor(rest, dtype=f64)


def test_joint_speed_central_differences():
    x = torch.zeros(5, 1, 3, dtype=f64)
    x[:, 0, 0] = torch.tensor([0.0, 1.0, 2.0, 4.0, 6.0])
    v = joint_speed(x, fps=10.0)[:, 0]
    assert torch.allclose(v, torch.tensor([10.0, 10.0, 15.0, 20.0, 20.0], dtype=f64))


def test_contact_labels_need_slow_and_low():
    feet, rest = _walk_feet()
    low = feet.clone()
    low[..., 2] -= rest  # the soles under the joints
    c = contact_labels(feet, low, 30.0, GroundConfig())
    lifted = (feet[..., 2] - rest) > 0.03
    assert not bool((c & lifted).any())  # never in contact while lifted above the band
    # planted frames (not moving, on the ground) are labelled
    planted = (joint_speed(feet, 30.0) < 1e-9) & ~lifted
    assert bool(c[planted].all()) and 0.3 < float(c.double().mean()) < 0.7
    # the same walk 10 cm higher is not in contact against z = 0, but is against its own plane
    up = low.clone()
    up[..., 2] += 0.10
    assert not bool(contact_labels(feet, up, 30.0, GroundConfig()).any())
    assert bool(contact_labels(feet, up, 30.0, GroundConfig(), torch.tensor([0.0, 0.0, 0.10], dtype=f64)).any())


def test_plane_fit_recovers_a_tilted_plane_and_keeps_the_prior_without_spread():
    g = torch.Generator().manual_seed(0)
    xy = torch.rand(200, 2, generator=g, dtype=f64) * 4 - 2
    true = torch.tensor([0.05, -0.03, 0.2], dtype=f64)
    z = plane_height(true, xy) + 0.002 * torch.randn(200, generator=g, dtype=f64)
    pts = torch.cat([xy, z[:, None]], -1)
    est = fit_ground_plane(pts, torch.ones(200, dtype=f64), GroundConfig())
    assert torch.allclose(est, true, atol=3e-3)
    # a gross outlier does not move it (Cauchy reweighting)
    pts2 = torch.cat([pts, torch.tensor([[0.0, 0.0, 1.5]], dtype=f64)])
    est2 = fit_ground_plane(pts2, torch.ones(201, dtype=f64), GroundConfig())
    assert torch.allclose(est2, true, atol=5e-3)
    # points along a line (x = 0): the slope across it stays at the prior's 0
    line = pts.clone()
    line[:, 0] = 0.0
    est3 = fit_ground_plane(line, torch.ones(200, dtype=f64), GroundConfig())
    assert abs(float(est3[0])) < 1e-6 and abs(float(est3[1]) - (-0.03)) < 3e-3


def test_each_planted_place_weighs_one_however_often_its_contact_flickers():
    sole = torch.zeros(60, 2, 3, dtype=f64)
    sole[:, 1, 0] = 0.5  # two places, 50 cm apart
    contact = torch.zeros(60, 2, dtype=torch.bool)
    contact[::3, 0] = True  # place 0: 20 one-frame runs
    contact[:, 1] = True  # place 1: one long run
    from smartmocap.fitting.ground import plant_points

    pts, w = plant_points(sole, contact)
    near0 = pts[:, 0] < 0.25
    assert float(w[near0].sum()) == pytest.approx(1.0) and float(w[~near0].sum()) == pytest.approx(1.0)


def test_estimate_ground_and_level_transform_put_the_soles_on_z0():
    feet, rest = _walk_feet(plane=(0.02, 0.04, 0.12))
    sole = feet.clone()
    sole[..., 2] -= rest
    plane, contact = estimate_ground(feet, sole, 30.0, GroundConfig())
    assert plane is not None
    assert abs(float(plane[2]) - 0.12) < 0.01 and abs(float(plane[1]) - 0.04) < 0.005
    R, t = level_transform(plane, torch.tensor([0.0, 1.0], dtype=f64))
    assert torch.allclose(R @ R.T, torch.eye(3, dtype=f64), atol=1e-12)
    n = torch.stack([-plane[0], -plane[1], torch.ones((), dtype=f64)])
    assert torch.allclose(R @ (n / n.norm()), torch.tensor([0.0, 0.0, 1.0], dtype=f64), atol=1e-12)
    levelled = sole[contact] @ R.T + t
    assert float(levelled[:, 2].abs().max()) < 0.01
    # too few contacts: no plane
    flying = feet.clone()
    flying[..., 2] += 1.0 + torch.arange(feet.shape[0], dtype=f64)[:, None]  # always rising fast
    assert estimate_ground(flying, flying, 30.0, GroundConfig())[0] is None


def test_level_state_removes_a_tilt_and_moves_the_cameras_along():
    bm = load_body_model("standin")
    T = 40
    ids, group = sole_vertices(bm)
    ctx = SimpleNamespace(body_model=bm, sole_ids=torch.as_tensor(ids), sole_group=torch.as_tensor(group), fps=30.0)
    # a body standing still in the rest pose, feet planted (heels and toes span the plane)
    transl = torch.zeros(1, T, 3, dtype=f64)
    go = axis_angle_to_matrix(torch.tensor([math.pi / 2, 0.0, 0.0], dtype=f64)).expand(1, T, 3, 3)  # Y-up body -> Z-up
    state = State(global_orient=go.clone(), body_pose=torch.eye(3, dtype=f64).expand(1, T, 21, 3, 3).clone(),
                  pose_z=torch.zeros(1, T, 32, dtype=f64), transl=transl, betas=torch.zeros(1, 10, dtype=f64),
                  R_w2c=torch.eye(3, dtype=f64).expand(1, 2, T, 3, 3).clone(),
                  t_w2c=torch.tensor([0.0, 0.0, 5.0], dtype=f64).expand(1, 2, T, 3).clone(), starts=[0], lengths=[T])
    # put its soles at z = 0 first, then tilt the world by 4 deg about X and lift it 7 cm
    from smartmocap.fitting.ground import state_feet

    low = float(state_feet(state, ctx)[1][0, :, :, 2].min())
    state.transl[..., 2] -= low
    Rt = axis_angle_to_matrix(torch.tensor([math.radians(4.0), 0.0, 0.0], dtype=f64))
    from smartmocap.fitting import chunks as ch

    pr = bm.rest_joints(state.betas)[..., 0, :]
    m = ch.transform_motion(ch.ChunkMotion(state.transl, state.global_orient, state.body_pose,
                                           torch.zeros(1, T, 1, 3, dtype=f64), state.betas),
                            Rt[None], torch.tensor([[0.0, 0.0, 0.07]], dtype=f64), pr)
    Rc, tc = ch.transform_extrinsics(Rt[None], torch.tensor([[0.0, 0.0, 0.07]], dtype=f64), state.R_w2c, state.t_w2c)
    tilted = State(m.global_orient, state.body_pose, state.pose_z, m.transl, state.betas, Rc, tc, [0], [T])
    out, info = level_state(tilted, ctx, GroundConfig(slope_prior=10.0))
    assert info["tilt_deg"] > 3.0 and info["contact_runs"] >= 2
    soles = state_feet(out, ctx)[1][0, :, :, 2]
    assert float(soles.min()) == pytest.approx(0.0, abs=0.01)
    # the level does not depend on the tilt it started from: the same heights as the untilted body levelled
    ref, _ = level_state(state, ctx, GroundConfig(slope_prior=10.0))
    assert torch.allclose(state_feet(out, ctx)[0][..., 2], state_feet(ref, ctx)[0][..., 2], atol=5e-3)
    # a world change: every foot point seen by a camera stays where that camera sees it
    def cam_points(s):
        pts = state_feet(s, ctx)[0][0]  # (T, 4, 3)
        return torch.einsum("tij,tpj->tpi", s.R_w2c[0, 0], pts) + s.t_w2c[0, 0][:, None]
    assert torch.allclose(cam_points(out), cam_points(tilted), atol=1e-9)
    # levelling off: unchanged
    same, info0 = level_state(tilted, ctx, GroundConfig(level=False))
    assert same is tilted and info0["tilt_deg"] is None


def test_contact_energies_known_values():
    heights = torch.tensor([[0.0, -0.01], [0.02, 0.0], [0.01, 0.03]], dtype=f64)  # (T=3, P=2) lowest sole points
    contact = torch.tensor([[1, 1], [1, 1], [0, 1]], dtype=torch.bool)
    # one-sided: (1,0) 0.02^2 and (2,1) 0.03^2 over 5 contact samples; -0.01 (in the ground) is the ground term's
    assert float(E.contact_height(heights, contact)) == pytest.approx((0.0004 + 0.0009) / 5)
    feet = torch.zeros(3, 2, 3, dtype=f64)
    feet[:, 1, 0] = torch.tensor([0.0, 0.01, 0.03])  # joint 1 slides 1 cm then 2 cm
    feet[:, 0, 1] = torch.tensor([0.0, 0.02, 0.02])  # joint 0 moves 2 cm, then lifts (not in contact)
    # slide: pairs in contact in both frames: (0-1, j0) 0.02^2, (0-1, j1) 0.01^2, (1-2, j1) 0.02^2
    assert float(E.contact_slide(feet, contact)) == pytest.approx((0.0004 + 0.0001 + 0.0004) / 3)
    none = torch.zeros_like(contact)
    assert float(E.contact_height(heights, none)) == 0.0 and float(E.contact_slide(feet, none)) == 0.0


def test_joint_acceleration_is_in_metres_per_second_squared():
    t = torch.arange(10, dtype=f64) / 30.0
    joints = torch.zeros(10, 2, 3, dtype=f64)
    joints[:, :, 2] = (0.5 * 9.81 * t**2)[:, None]  # free fall
    assert float(E.joint_acceleration(joints, 30.0)) == pytest.approx(9.81**2, rel=1e-9)
    assert float(E.joint_acceleration(joints[:2], 30.0)) == 0.0


def test_agreement_scale_separates_one_bad_view_from_consistent_evidence():
    obs = torch.zeros(4, 1, 1, 2, dtype=f64)
    conf = torch.ones(4, 1, 1, dtype=f64)
    # one view's gross error: the median of the others keeps the scale at sigma
    pred = torch.zeros(4, 1, 1, 2, dtype=f64)
    pred[0, ..., 0] = 300.0
    pred[1:, ..., 0] = 5.0
    assert float(E.agreement_scale(pred, obs, conf, 50.0, 2.0)) == 50.0
    # every view sees the point 100 px away: the scale grows so the point pulls
    pred[:, ..., 0] = 100.0
    assert float(E.agreement_scale(pred, obs, conf, 50.0, 2.0)) == pytest.approx(200.0)
    # two views only: sigma
    conf2 = conf.clone()
    conf2[2:] = 0.0
    assert float(E.agreement_scale(pred, obs, conf2, 50.0, 2.0)) == 50.0
    # a per-point scale in the reprojection term: a 100 px residual costs less than sigma^2 at 50, r^2-like at 200
    e50 = float(E.reprojection(pred, obs, conf, sigma_px=50.0))
    e200 = float(E.reprojection(pred, obs, conf, sigma_px=E.agreement_scale(pred, obs, conf, 50.0, 2.0)))
    assert e50 < 2500.0 < e200 < 10000.0


def test_rotation_acceleration_is_in_radians_per_second_squared():
    # a constant angular acceleration alpha about a fixed axis: angle 0.5 alpha t^2
    alpha, fps = 3.0, 30.0
    t = torch.arange(12, dtype=f64) / fps
    axis = torch.tensor([0.3, -0.5, 0.8], dtype=f64)
    axis = axis / axis.norm()
    R = axis_angle_to_matrix((0.5 * alpha * t**2)[:, None] * axis)[:, None]  # (T, 1, 3, 3)
    got = float(E.rotation_acceleration(R, fps))
    assert got == pytest.approx(alpha**2, rel=2e-3)  # the sine of a small step: exact to O(step^2)
    # steady turning costs nothing, and a constant world rotation changes nothing
    steady = axis_angle_to_matrix((2.0 * t)[:, None] * axis)[:, None]
    assert float(E.rotation_acceleration(steady, fps)) == pytest.approx(0.0, abs=1e-18)
    Q = axis_angle_to_matrix(torch.tensor([1.0, 2.0, -0.5], dtype=f64))
    assert float(E.rotation_acceleration(Q @ R, fps)) == pytest.approx(got, rel=1e-9)
    # the mean over rotations, and too few frames give 0
    both = torch.cat([R, steady], 1)
    assert float(E.rotation_acceleration(both, fps)) == pytest.approx(got / 2, rel=1e-9)
    assert float(E.rotation_acceleration(R[:2], fps)) == 0.0
    with pytest.raises(ValueError, match="R_w must be"):
        E.rotation_acceleration(R[:, 0], fps)

