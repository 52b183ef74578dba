import math
from types import SimpleNamespace

import pytest
import torch

from smartmocap.body import motion
from smartmocap.body.skeleton import PARENTS
from smartmocap.geometry import canonical as can
from smartmocap.geometry import rotations as rot

F64 = torch.float64
BODY_TO_ZUP = torch.tensor([[-1.0, 0, 0], [0, 0, 1], [0, 1, 0]], dtype=F64)


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


class FakeBodyModel:
    """SMPL-like kinematics with fixed random rest joints (BodyModel call signature)."""

    num_betas = 10

    def __init__(self, g):
        self.J_rest = torch.randn(24, 3, generator=g, dtype=F64) * 0.3
        self.J_rest[0] = torch.tensor([0.0, 0.9, 0.02], dtype=F64)  # pelvis off the origin, as SMPL
        self.calls = []

    def __call__(self, betas, global_orient, body_pose, transl, return_vertices=True):
        self.calls.append((betas, return_vertices))
        lead = global_orient.shape[:-2]
        eye = torch.eye(3, dtype=F64).expand(lead + (2, 3, 3))
        R_local = torch.cat([global_orient[..., None, :, :], body_pose, eye], -3)
        R_g = motion.global_rotations(R_local, PARENTS)
        pos = [self.J_rest[0].expand(lead + (3,))]
        for j in range(1, 24):
            p = PARENTS[j]
            pos.append(pos[p] + (R_g[..., p, :, :] @ (self.J_rest[j] - self.J_rest[p])[:, None])[..., 0])
        joints = torch.stack(pos, -2) + transl[..., None, :]
        return SimpleNamespace(vertices=None, joints=joints, R_global=R_g)


def _random_smpl_motion(g, lead=(), T=5):
    go = rot.rotation_about_z(torch.rand(lead + (T,), generator=g, dtype=F64) * 2 * math.pi) @ BODY_TO_ZUP \
        @ rot.axis_angle_to_matrix(torch.randn(lead + (T, 3), generator=g, dtype=F64) * 0.2)
    pose = rot.axis_angle_to_matrix(torch.randn(lead + (T, 21, 3), generator=g, dtype=F64) * 0.3)
    transl = torch.randn(lead + (T, 3), generator=g, dtype=F64) + torch.tensor([2.0, 1.0, 0.0], dtype=F64)
    return go, pose, transl


def test_global_rotations_hand_computed_chain():
    g = _gen(1)
    L = rot.random_rotation((2, 4), generator=g, dtype=F64)
    G = motion.global_rotations(L, [-1, 0, 1, 0])
    expected = torch.stack([L[:, 0], L[:, 0] @ L[:, 1], L[:, 0] @ L[:, 1] @ L[:, 2], L[:, 0] @ L[:, 3]], 1)
    assert torch.allclose(G, expected, atol=1e-12)
    # concrete: two 90-degree turns about z compose to 180 degrees
    q = rot.rotation_about_z(torch.tensor([math.pi / 2, math.pi / 2], dtype=F64))
    G2 = motion.global_rotations(q, torch.tensor([-1, 0]))
    assert torch.allclose(G2[1], torch.diag(torch.tensor([-1.0, -1.0, 1.0], dtype=F64)), atol=1e-12)
    with pytest.raises(ValueError, match="parents"):
        motion.global_rotations(L, [-1, 0, 1])
    with pytest.raises(ValueError, match="before children"):
        motion.global_rotations(L, [-1, 2, 0, 0])


def test_features_layout_and_round_trips():
    g = _gen(2)
    R = rot.random_rotation((3, 25, 22), generator=g, dtype=F64)
    p = torch.randn(3, 25, 22, 3, generator=g, dtype=F64)
    x = motion.motion_features(R, p)
    assert x.shape == (3, 25, 22, 9)
    assert torch.equal(x[..., :6], rot.matrix_to_rot6d(R))
    assert torch.equal(motion.features_to_positions(x), p)
    assert torch.allclose(motion.features_to_rotations(x), R, atol=1e-12)
    flat = motion.flatten_features(x)
    assert flat.shape == (3, 25, 198)
    # joint-major: index 9 * joint + feature
    assert torch.equal(flat[1, 7, 9 * 13 + 4], x[1, 7, 13, 4])
    assert torch.equal(flat[0, 2, 9 * 21 + 8], p[0, 2, 21, 2])
    assert torch.equal(motion.unflatten_features(flat), x)
    with pytest.raises(ValueError, match="198"):
        motion.unflatten_features(flat[..., :197])
    with pytest.raises(ValueError, match="unflatten_features"):
        motion.features_to_positions(flat)


def test_smpl_features_world_match_model_output():
    g = _gen(3)
    bm = FakeBodyModel(g)
    go, pose, transl = _random_smpl_motion(g, lead=(2,))
    x = motion.smpl_motion_features(bm, go, pose, transl, canonicalize=False)
    betas, return_vertices = bm.calls[-1]
    assert betas.shape == (2, 5, 10) and torch.all(betas == 0) and return_vertices is False
    out = bm(torch.zeros(2, 5, 10, dtype=F64), go, pose, transl)
    assert x.shape == (2, 5, 22, 9)
    assert torch.allclose(motion.features_to_positions(x), out.joints[..., :22, :])
    assert torch.allclose(motion.features_to_rotations(x), out.R_global[..., :22, :, :], atol=1e-12)


def test_canonical_features_first_frame_and_invariance():
    g = _gen(4)
    bm = FakeBodyModel(g)
    go, pose, transl = _random_smpl_motion(g, lead=(3,))
    x = motion.smpl_motion_features(bm, go, pose, transl)
    pos, R = motion.features_to_positions(x), motion.features_to_rotations(x)
    assert torch.allclose(pos[:, 0, 0, :2], torch.zeros(3, 2, dtype=F64), atol=1e-12)
    assert torch.allclose(can.forward_direction(R[:, 0, 0]),
                          torch.tensor([0.0, 1.0, 0.0], dtype=F64).expand(3, 3), atol=1e-12)
    # the same motion turned about the vertical and shifted on the ground: SMPL rotates about
    # the rest pelvis p0, so transl' = Rz (transl + p0) - p0 + d
    Rz = rot.rotation_about_z(torch.rand(3, generator=g, dtype=F64) * 2 * math.pi)[:, None]
    d = torch.randn(3, 1, 3, generator=g, dtype=F64) * torch.tensor([4.0, 4.0, 0.0], dtype=F64)
    p0 = bm.J_rest[0]
    transl2 = (Rz @ (transl + p0)[..., None])[..., 0] - p0 + d
    x2 = motion.smpl_motion_features(bm, Rz @ go, pose, transl2)
    assert torch.allclose(x, x2, atol=1e-10)
    # and the world motion itself did change
    w1 = motion.smpl_motion_features(bm, go, pose, transl, canonicalize=False)
    w2 = motion.smpl_motion_features(bm, Rz @ go, pose, transl2, canonicalize=False)
    assert (w1 - w2).abs().max() > 0.1


def test_shape_errors():
    with pytest.raises(ValueError, match="must be"):
        motion.motion_features(torch.zeros(5, 22, 3, 3), torch.zeros(5, 21, 3))
    with pytest.raises(ValueError, match="disagree"):
        motion.smpl_motion_features(None, torch.zeros(5, 3, 3), torch.zeros(4, 21, 3, 3), torch.zeros(5, 3))


def test_standin_body_model():
    """On the shipped stand-in (a missing asset fails here: it ships with the package)."""
    from smartmocap.body.model import STANDIN_PATH, load_body_model

    assert STANDIN_PATH.is_file(), f"shipped asset missing: {STANDIN_PATH}"
    bm = load_body_model("standin")
    g = _gen(5)
    go, pose, transl = (a.float() for a in _random_smpl_motion(g, T=4))
    x = motion.smpl_motion_features(bm, go, pose, transl)
    assert x.shape == (4, 22, 9)
    p0 = bm.rest_joints(torch.zeros(10))[0]
    Rz = rot.rotation_about_z(torch.tensor(1.3))
    d = torch.tensor([1.5, -0.7, 0.0])
    x2 = motion.smpl_motion_features(bm, Rz @ go, pose, (transl + p0) @ Rz.T - p0 + d)
    assert torch.allclose(x, x2, atol=1e-4)
    assert torch.allclose(motion.features_to_positions(x)[0, 0, :2], torch.zeros(2), atol=1e-5)
