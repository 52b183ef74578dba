"""Gradients that fitting relies on, checked against central finite differences in float64.

The body model is driven the way fitting drives it: rotations as 6D parameters (the optimized
representation, docs/FORMATS.md) or axis-angle (the file representation) turned into matrices,
betas and translation as they are. ``torch.autograd.gradcheck`` compares every entry of the
analytical Jacobian with finite differences (eps 1e-6, tolerance 1e-6 absolute + 1e-5 relative).
"""

import math

import numpy as np
import pytest
import torch
from torch.autograd import gradcheck

from smartmocap.body import motion
from smartmocap.body.model import BodyModel, load_body_model
from smartmocap.body.skeleton import NUM_BODY_JOINTS, NUM_JOINTS
from smartmocap.geometry import canonical as can
from smartmocap.geometry import rotations as rot

F64 = torch.float64
GC = {"eps": 1e-6, "atol": 1e-6, "rtol": 1e-5}
BODY_TO_ZUP = torch.tensor([[-1.0, 0, 0], [0, 0, 1], [0, 1, 0]], dtype=F64)


def _gen(seed):
    return torch.Generator().manual_seed(seed)


def _small_smpl(seed=0, V=40):
    """A small SMPL-layout model WITH pose correctives (the stand-in has none), float64."""
    rng = np.random.default_rng(seed)
    Jr = rng.random((NUM_JOINTS, V)) + 1e-3
    Jr /= Jr.sum(1, keepdims=True)
    w = rng.random((V, NUM_BODY_JOINTS)) ** 4
    w /= w.sum(1, keepdims=True)
    return BodyModel(rng.normal(size=(V, 3)) * 0.3, rng.normal(size=(V, 3, 10)) * 0.02,
                     rng.normal(size=(V, 3, (NUM_BODY_JOINTS - 1) * 9)) * 0.02, Jr, w,
                     rng.integers(0, V, size=(20, 3)), "smpl", {}, dtype=F64)


@pytest.fixture(scope="module")
def standin64():
    return load_body_model("standin", dtype=F64)


def _pose6d(g, lead):
    """Perturbed 6D parameters near plausible poses (not orthonormal: as during optimization)."""
    go = rot.matrix_to_rot6d(rot.random_rotation(lead, generator=g, dtype=F64))
    bp = rot.axis_angle_to_rot6d(0.4 * torch.randn(lead + (21, 3), generator=g, dtype=F64))
    return (go + 0.05 * torch.randn(go.shape, generator=g, dtype=F64),
            bp + 0.05 * torch.randn(bp.shape, generator=g, dtype=F64))


@pytest.mark.parametrize("which", ["standin", "smpl_with_posedirs"])
def test_joints_and_points_gradcheck_6d(standin64, which):
    m = standin64 if which == "standin" else _small_smpl()
    assert m.posedirs.shape[-1] == (0 if which == "standin" else 189)
    ids = [m.landmarks["nose"], m.landmarks["left_heel"], 17] if which == "standin" else [0, 17, 33]
    g = _gen(1)
    go6, bp6 = _pose6d(g, (2,))
    betas = torch.randn(2, 10, generator=g, dtype=F64)
    tr = torch.randn(2, 3, generator=g, dtype=F64)
    inputs = tuple(t.clone().requires_grad_(True) for t in (betas, go6, bp6, tr))

    def f(b, go, bp, t):
        return m.joints_and_points(b, rot.rot6d_to_matrix(go), rot.rot6d_to_matrix(bp), t, ids)

    assert gradcheck(f, inputs, **GC)
    # and the gradients are finite and not trivially zero for every input
    j, p = f(*inputs)
    (j.square().sum() + p.square().sum()).backward()
    for t in inputs:
        assert torch.isfinite(t.grad).all() and t.grad.abs().max() > 1e-3


def test_forward_gradcheck_axis_angle_and_translation_is_a_shift(standin64):
    """The full forward (vertices too) with axis-angle pose, on one body; d joints / d transl = I."""
    m = standin64
    g = _gen(2)
    aa = (0.4 * torch.randn(22, 3, generator=g, dtype=F64)).requires_grad_(True)
    betas = torch.randn(10, generator=g, dtype=F64).requires_grad_(True)
    tr = torch.randn(3, generator=g, dtype=F64).requires_grad_(True)
    ids = torch.tensor([0, 1000, 4000, 7000])

    def f(a, b, t):
        R = rot.axis_angle_to_matrix(a)
        out = m(b, R[0], R[1:], t)
        return out.joints[:NUM_BODY_JOINTS], out.vertices[ids]

    assert gradcheck(f, (aa, betas, tr), **GC)
    Jt = torch.autograd.functional.jacobian(lambda t: f(aa.detach(), betas.detach(), t)[0], tr.detach())
    assert torch.allclose(Jt, torch.eye(3, dtype=F64).expand(NUM_BODY_JOINTS, 3, 3))


def test_rest_joints_gradient_is_the_joint_shape_directions(standin64):
    m = standin64
    b = torch.randn(10, generator=_gen(3), dtype=F64)
    Jb = torch.autograd.functional.jacobian(m.rest_joints, b)  # (24, 3, 10)
    assert torch.allclose(Jb, m.J_shapedirs, atol=1e-12)


def test_motion_features_gradcheck():
    g = _gen(4)
    d6 = torch.randn(2, 3, 4, 6, generator=g, dtype=F64).requires_grad_(True)
    pos = torch.randn(2, 3, 4, 3, generator=g, dtype=F64).requires_grad_(True)
    assert gradcheck(lambda a, p: motion.motion_features(rot.rot6d_to_matrix(a), p), (d6, pos), **GC)


def _zup_root6d(g, T):
    """6D root orientations of an upright body in the Z-up world, turned and tilted a little."""
    R = rot.rotation_about_z(torch.rand(T, generator=g, dtype=F64) * 2 * math.pi) @ BODY_TO_ZUP \
        @ rot.axis_angle_to_matrix(0.2 * torch.randn(T, 3, generator=g, dtype=F64))
    return rot.matrix_to_rot6d(R)


@pytest.mark.parametrize("canonicalize", [True, False])
def test_smpl_motion_features_gradcheck(standin64, canonicalize):
    """Through the body (betas = 0), FK and the frame-0 canonical transform."""
    g = _gen(5)
    T = 2
    go6 = _zup_root6d(g, T).requires_grad_(True)
    bp6 = rot.axis_angle_to_rot6d(0.3 * torch.randn(T, 21, 3, generator=g, dtype=F64)).requires_grad_(True)
    tr = (torch.randn(T, 3, generator=g, dtype=F64) + torch.tensor([2.0, 1.0, 0.0], dtype=F64)).requires_grad_(True)

    def f(go, bp, t):
        return motion.smpl_motion_features(standin64, rot.rot6d_to_matrix(go), rot.rot6d_to_matrix(bp), t,
                                           canonicalize=canonicalize)

    assert gradcheck(f, (go6, bp6, tr), **GC)
    x = f(go6, bp6, tr)
    x.square().sum().backward()
    assert all(torch.isfinite(t.grad).all() for t in (go6, bp6, tr))
    if canonicalize:
        # frame 0's root ground position is pinned at the origin: no gradient reaches transl[0, :2]
        # through the root position feature of frame 0
        tr.grad = None
        f(go6, bp6, tr)[0, 0, 6:8].sum().backward()
        assert tr.grad.abs().max() < 1e-12


def test_canonicalize_motion_gradcheck_both_forward_sources():
    g = _gen(6)
    T, J = 3, 4
    R6 = torch.randn(T, J, 6, generator=g, dtype=F64)
    R6[0, 0] = _zup_root6d(g, 1)[0]
    R6.requires_grad_(True)
    joints = torch.randn(T, J, 3, generator=g, dtype=F64)
    joints[0, 1], joints[0, 2] = torch.tensor([0.1, 0.0, 0.9]), torch.tensor([-0.1, 0.0, 0.9])  # hips apart
    joints.requires_grad_(True)

    def with_rotations(r6, jw):
        jc, Rc, (R, t) = can.canonicalize_motion(jw, rot.rot6d_to_matrix(r6))
        return jc, Rc, R, t

    def from_hips(jw):
        jc, _, (R, t) = can.canonicalize_motion(jw, None)
        return jc, R, t

    assert gradcheck(with_rotations, (R6, joints), **GC)
    assert gradcheck(from_hips, (joints,), **GC)


@pytest.mark.parametrize("tilt", [0.0, 1e-5])
def test_canonical_transform_gradient_finite_when_forward_is_vertical(tilt):
    """Lying face-up: forward is (nearly exactly) vertical and the body's Y axis is used instead;
    the discarded branch's division by a ~zero ground norm must not poison the gradient."""
    R = rot.axis_angle_to_matrix(torch.tensor([tilt, 0.0, 0.0], dtype=F64))  # body +Z = world up
    assert R[2, 2] > 0.999 and torch.linalg.vector_norm(R[:2, 2]) < can._DEGENERATE
    r6 = rot.matrix_to_rot6d(R).requires_grad_(True)
    root = torch.tensor([0.3, -0.2, 0.1], dtype=F64, requires_grad=True)
    Rc, t = can.canonical_transform(rot.rot6d_to_matrix(r6), root)
    (Rc.sum() + t.sum()).backward()
    assert torch.isfinite(r6.grad).all() and torch.isfinite(root.grad).all()
    # away from the switch the degenerate branch is smooth: it matches finite differences too
    assert gradcheck(lambda a, b: can.canonical_transform(rot.rot6d_to_matrix(a), b),
                     (r6.detach().clone().requires_grad_(True), root.detach().clone().requires_grad_(True)), **GC)
