import math

import numpy as np
import pytest
import torch

from smartmocap.body.model import load_body_model
from smartmocap.fitting import chunks as ch
from smartmocap.fitting.state import State
from smartmocap.fitting.stitch import merge_group, pad_states, split_state, stitch_groups, to_chunk_worlds
from smartmocap.geometry import rotations as rot
from smartmocap.geometry.canonical import apply_to_rotations, apply_transform, canonical_transform
from smartmocap.synth.motion import builtin_motion, ground_motion, motion_tensors

F64 = torch.float64


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def _ground_rigid(g, lead=(), dtype=F64, shift=5.0):
    R = rot.rotation_about_z(torch.rand(lead, generator=g, dtype=dtype) * 2 * math.pi)
    t = torch.randn(lead + (3,), generator=g, dtype=dtype) * shift
    t[..., 2] = 0.0
    return R, t


# ---------------------------------------------------------------------------------------------
# chunk_starts / group_starts
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("length,overlap", [(25, 10), (25, 0), (25, 2), (25, 24), (10, 8), (7, 3), (1, 0)])
@pytest.mark.parametrize("T", [25, 26, 34, 35, 36, 40, 41, 85, 90, 151])
def test_chunk_starts_cover_every_frame(T, length, overlap):
    if T < length:
        pytest.skip("shorter than a chunk")
    starts = ch.chunk_starts(T, length, overlap)
    assert starts[0] == 0 and starts[-1] + length == T
    assert all(b > a for a, b in zip(starts, starts[1:]))
    covered = torch.zeros(T, dtype=torch.long)
    for s in starts:
        covered[s:s + length] += 1
    assert bool((covered >= 1).all())
    overlaps = [a + length - b for a, b in zip(starts, starts[1:])]
    # every overlap but the last is exactly `overlap`; the last is at least that and < length
    assert all(o == overlap for o in overlaps[:-1])
    if overlaps:
        assert overlap <= overlaps[-1] < length
    # no chunk is redundant: the stride-grid is the minimal cover ending at T
    assert len(starts) == math.ceil((T - length) / (length - overlap)) + 1


def test_chunk_starts_examples_and_errors():
    assert ch.chunk_starts(25) == [0]
    assert ch.chunk_starts(40) == [0, 15]
    assert ch.chunk_starts(41) == [0, 15, 16]  # the last chunk shifted back: overlap 24
    assert ch.chunk_starts(85) == [0, 15, 30, 45, 60]
    with pytest.raises(ValueError, match="shorter than one chunk"):
        ch.chunk_starts(24, 25, 10)
    with pytest.raises(ValueError, match="overlap"):
        ch.chunk_starts(100, 25, 25)
    with pytest.raises(ValueError, match="overlap"):
        ch.chunk_starts(100, 25, -1)
    with pytest.raises(ValueError, match="length"):
        ch.chunk_starts(100, 0, 0)


def test_group_starts():
    assert ch.group_starts(5, 2) == [[0, 1], [2, 3], [4]]
    assert ch.group_starts(6, 3) == [[0, 1, 2], [3, 4, 5]]
    assert ch.group_starts(5, -1) == [[0, 1, 2, 3, 4]]
    assert ch.group_starts(3, 10) == [[0, 1, 2]]
    assert ch.group_starts(4, 1) == [[0], [1], [2], [3]]
    assert ch.group_starts(1, -1) == [[0]]
    for bad in (0, -2):
        with pytest.raises(ValueError, match="stitch_len"):
            ch.group_starts(5, bad)
    with pytest.raises(ValueError, match="at least one chunk"):
        ch.group_starts(0, 2)


# ---------------------------------------------------------------------------------------------
# split / merge
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("T,length,overlap", [(25, 25, 10), (41, 25, 10), (90, 25, 10), (50, 10, 8), (33, 7, 0)])
def test_split_merge_round_trip(T, length, overlap):
    x = torch.randn(T, 4, 3, generator=_gen(1), dtype=F64)
    starts = ch.chunk_starts(T, length, overlap)
    c = ch.split(x, starts, length)
    assert c.shape == (len(starts), length, 4, 3)
    for i, s in enumerate(starts):
        assert torch.equal(c[i], x[s:s + length])
    assert torch.equal(ch.merge(c, starts, T, "first"), x)
    assert torch.allclose(ch.merge(c, starts, T, "linear"), x, atol=1e-12, rtol=0)
    # a list of per-chunk tensors works the same, and float32 stays close
    assert torch.allclose(ch.merge(list(c), starts, T), x, atol=1e-12, rtol=0)
    x32 = x.float()
    assert torch.allclose(ch.merge(ch.split(x32, starts, length), starts, T), x32, atol=1e-6, rtol=0)


def test_merge_weights_ramp_and_partition_of_unity():
    # two chunks of 25 with 10 shared frames: chunk 1 ramps 1/11 .. 10/11
    w = ch.merge_weights([0, 15], 25, 40, dtype=F64)
    assert torch.allclose(w[1][:10], torch.arange(1, 11, dtype=F64) / 11)
    assert torch.allclose(w[0][15:], 1 - torch.arange(1, 11, dtype=F64) / 11)
    assert torch.equal(w[0][:15], torch.ones(15, dtype=F64)) and torch.equal(w[1][10:], torch.ones(15, dtype=F64))
    # constant chunks 0 and 1 blend into the ramp; "first" keeps chunk 0 over the overlap
    c = torch.stack([torch.zeros(25), torch.ones(25)])
    lin = ch.merge(c, [0, 15], 40)
    assert torch.allclose(lin[15:25], torch.arange(1, 11).float() / 11)
    assert torch.equal(ch.merge(c, [0, 15], 40, "first"), torch.cat([torch.zeros(25), torch.ones(15)]))
    # heavy overlaps (three or more chunks per frame) and a shifted last chunk: still sums to 1, all > 0
    for T, L, o in [(50, 10, 8), (41, 25, 10), (26, 25, 24)]:
        starts = ch.chunk_starts(T, L, o)
        for blend in ("linear", "first"):
            w = ch.merge_weights(starts, L, T, blend, dtype=F64)
            total = torch.zeros(T, dtype=F64)
            for s, wi in zip(starts, w):
                total[s:s + L] += wi
            assert torch.allclose(total, torch.ones(T, dtype=F64), atol=1e-12)
            if blend == "linear":
                assert all(bool((wi > 0).all()) for wi in w)


def test_split_merge_errors():
    x = torch.zeros(30, 3)
    with pytest.raises(ValueError, match="do not fit"):
        ch.split(x, [0, 10], 25)
    c = torch.zeros(2, 10, 3)
    with pytest.raises(ValueError, match="in no chunk"):
        ch.merge(c, [0, 12], 22)  # frames 10, 11 missing
    with pytest.raises(ValueError, match="span frames"):
        ch.merge(c, [0, 5], 30)  # does not reach frame 30
    with pytest.raises(ValueError, match="strictly increase"):
        ch.merge(c, [0, 0], 10)
    with pytest.raises(ValueError, match="blend"):
        ch.merge(c, [0, 5], 15, "mean")


def test_merge_is_differentiable():
    c = torch.randn(3, 10, 2, generator=_gen(2), dtype=F64, requires_grad=True)
    out = ch.merge(c, [0, 6, 12], 22)
    out.sum().backward()
    # each frame's weights sum to 1, so d(sum)/d(chunk) is the weight itself
    w = ch.merge_weights([0, 6, 12], 10, 22, dtype=F64)
    assert torch.allclose(c.grad[..., 0], torch.stack(w))


def test_merge_rotations():
    T, L, o = 41, 25, 10
    g = _gen(3)
    R = rot.random_rotation((T, 5), generator=g, dtype=F64)
    starts = ch.chunk_starts(T, L, o)
    back = ch.merge_rotations(ch.split(R, starts, L), starts, T)
    assert back.shape == (T, 5, 3, 3)
    assert torch.allclose(back, R, atol=1e-12)
    assert torch.equal(ch.merge_rotations(ch.split(R, starts, L), starts, T, "first"), R)
    # disagreeing chunks: Rz(0) and Rz(a) with weights 1/2, 1/2 at the middle frame of a 3-frame overlap
    a = 1.2
    c0 = torch.eye(3, dtype=F64).expand(10, 3, 3)
    c1 = rot.rotation_about_z(torch.tensor(a, dtype=F64)).expand(10, 3, 3)
    m = ch.merge_rotations(torch.stack([c0, c1]), [0, 7], 17)
    assert torch.allclose(m[8], rot.rotation_about_z(torch.tensor(a / 2, dtype=F64)), atol=1e-12)
    assert torch.equal(m[:7], c0[:7]) and torch.equal(m[10:], c1[3:])
    # every output is a proper rotation, also for random disagreeing chunks
    r = rot.random_rotation((2, 10, 4), generator=g, dtype=F64)
    m = ch.merge_rotations(r, [0, 7], 17)
    eye = torch.eye(3, dtype=F64)
    assert torch.allclose(m.transpose(-1, -2) @ m, eye.expand_as(m), atol=1e-10)
    assert torch.allclose(torch.det(m), torch.ones(17, 4, dtype=F64), atol=1e-10)
    # a weighted chordal mean of rotations about one axis stays about that axis, between the two
    angles = torch.linspace(0, 1, 3, dtype=F64)[:, None] * torch.tensor([0.0, 0.9], dtype=F64)
    rz = rot.rotation_about_z(angles.T.reshape(2, 3))  # chunk 0: angle 0, chunk 1: 0, 0.45, 0.9
    m = ch.merge_rotations(rz, [0, 1], 4)
    assert torch.allclose(m[..., 2, 2], torch.ones(4, dtype=F64))
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        ch.merge_rotations(torch.zeros(2, 10, 3), [0, 5], 15)


def test_project_to_so3():
    g = _gen(4)
    R = rot.random_rotation((6,), generator=g, dtype=F64)
    assert torch.allclose(ch.project_to_so3(R), R, atol=1e-12)
    noisy = R + 0.05 * torch.randn(6, 3, 3, generator=g, dtype=F64)
    P = ch.project_to_so3(noisy)
    assert torch.allclose(torch.det(P), torch.ones(6, dtype=F64))
    reflected = -R  # det -1: the nearest rotation is not -R itself
    assert torch.allclose(torch.det(ch.project_to_so3(reflected)), torch.ones(6, dtype=F64))


# ---------------------------------------------------------------------------------------------
# ground_transform
# ---------------------------------------------------------------------------------------------

def test_ground_transform_recovers_known_transform():
    g = _gen(5)
    b = torch.randn(4, 30, 3, generator=g, dtype=F64) * 2
    R, t = _ground_rigid(g, (4,))
    a = apply_transform(R, t, b)
    R_hat, t_hat = ch.ground_transform(a, b)
    assert torch.allclose(R_hat, R, atol=1e-12) and torch.allclose(t_hat, t, atol=1e-12)
    # a z offset (or any z difference) in the data is not fitted: same R, t, and t_z stays 0
    a_up = a.clone()
    a_up[..., 2] += 0.7
    a_up[..., 3, 2] -= 3.0
    R_up, t_up = ch.ground_transform(a_up, b)
    assert torch.allclose(R_up, R, atol=1e-12) and torch.allclose(t_up, t, atol=1e-12)
    assert bool((t_up[..., 2] == 0).all())
    assert torch.allclose(apply_transform(R_up, t_up, b)[..., 2], b[..., 2])  # z left untouched
    # broadcasting: one point set b against a batch of a
    R1, t1 = ch.ground_transform(a, b[0])
    assert R1.shape == (4, 3, 3) and torch.allclose(R1[0], R[0], atol=1e-12)
    # float32 keeps its dtype
    Rf, tf = ch.ground_transform(a.float(), b.float())
    assert Rf.dtype == torch.float32 and torch.allclose(Rf.double(), R, atol=1e-5)


def test_ground_transform_weights():
    g = _gen(6)
    b = torch.randn(40, 3, generator=g, dtype=F64)
    R, t = _ground_rigid(g)
    a = apply_transform(R, t, b)
    bad = a.clone()
    bad[:10] += torch.randn(10, 3, generator=g, dtype=F64) * 3  # outliers
    w = torch.ones(40, dtype=F64)
    w[:10] = 0.0
    R_hat, t_hat = ch.ground_transform(bad, b, w)
    assert torch.allclose(R_hat, R, atol=1e-12) and torch.allclose(t_hat, t, atol=1e-12)
    R_all, _ = ch.ground_transform(bad, b)
    assert not torch.allclose(R_all, R, atol=1e-3)  # unweighted, the outliers pull it off
    # uniform weights == no weights; integer-valued weights == repeated points
    R2, t2 = ch.ground_transform(bad, b, torch.full((40,), 3.0, dtype=F64))
    R3, t3 = ch.ground_transform(bad, b)
    assert torch.allclose(R2, R3, atol=1e-12) and torch.allclose(t2, t3, atol=1e-12)
    w2 = torch.ones(40, dtype=F64)
    w2[5] = 2.0
    R4, t4 = ch.ground_transform(bad, b, w2)
    R5, t5 = ch.ground_transform(torch.cat([bad, bad[5:6]]), torch.cat([b, b[5:6]]))
    assert torch.allclose(R4, R5, atol=1e-12) and torch.allclose(t4, t5, atol=1e-12)


def test_ground_transform_is_the_least_squares_optimum():
    g = _gen(7)
    b = torch.randn(50, 3, generator=g, dtype=F64)
    R, t = _ground_rigid(g)
    a = apply_transform(R, t, b) + 0.3 * torch.randn(50, 3, generator=g, dtype=F64)
    w = torch.rand(50, generator=g, dtype=F64)
    R_hat, t_hat = ch.ground_transform(a, b, w)
    theta = torch.atan2(R_hat[1, 0], R_hat[0, 0]).clone().requires_grad_(True)
    txy = t_hat[:2].clone().requires_grad_(True)
    Rz = rot.rotation_about_z(theta)
    res = (b @ Rz.T)[:, :2] + txy - a[:, :2]
    cost = (w * (res ** 2).sum(-1)).sum()
    g_theta, g_t = torch.autograd.grad(cost, (theta, txy))
    assert abs(float(g_theta)) < 1e-10 and float(g_t.abs().max()) < 1e-10
    # and nearby transforms cost more
    for dth in (1e-3, -1e-3):
        Rz2 = rot.rotation_about_z(theta.detach() + dth)
        res2 = (b @ Rz2.T)[:, :2] + txy.detach() - a[:, :2]
        assert float((w * (res2 ** 2).sum(-1)).sum()) > float(cost.detach())


def test_ground_transform_degenerate():
    a = torch.tensor([[1.0, 2.0, 3.0]], dtype=F64)
    b = torch.tensor([[-1.0, 0.5, 0.0]], dtype=F64)
    R, t = ch.ground_transform(a, b)  # one point: no rotation information
    assert torch.equal(R, torch.eye(3, dtype=F64))
    assert torch.allclose(t, torch.tensor([2.0, 1.5, 0.0], dtype=F64))
    R0, t0 = ch.ground_transform(a, b, torch.zeros(1, dtype=F64))  # no weight: identity
    assert torch.equal(R0, torch.eye(3, dtype=F64)) and torch.equal(t0, torch.zeros(3, dtype=F64))
    with pytest.raises(ValueError, match="M, 3"):
        ch.ground_transform(torch.zeros(5, 2), torch.zeros(5, 2))


# ---------------------------------------------------------------------------------------------
# stitching SMPL chunks cut from one known motion
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def body():
    return load_body_model("standin", dtype=F64)


def _true_motion(body, T, seed=0):
    m = builtin_motion(T, rng=np.random.default_rng(seed))
    m.betas = np.random.default_rng(seed + 1).normal(size=10) * 0.5
    m = ground_motion(m, body, per_frame=True)
    betas, go, bp, transl = motion_tensors(m, dtype=F64)
    with torch.no_grad():
        joints = body(betas=betas, global_orient=go, body_pose=bp, transl=transl, return_vertices=False).joints[:, :22]
    pelvis_rest = body.rest_joints(betas[0])[0]
    return dict(betas=betas[0], go=go, bp=bp, transl=transl, joints=joints, pelvis_rest=pelvis_rest)


def _chunk_worlds(truth, starts, L, kind, seed=0):
    """Each chunk in its own world: the canonical ground frame of its first frame (the fitter's
    chunk world), or a random ground-plane transform."""
    N = len(starts)
    go_c = ch.split(truth["go"], starts, L)
    j_c = ch.split(truth["joints"], starts, L)
    if kind == "canonical":
        Rw, tw = canonical_transform(go_c[:, 0], j_c[:, 0, 0])
    else:
        Rw, tw = _ground_rigid(_gen(seed), (N,))
    motion = ch.ChunkMotion(transl=ch.split(truth["transl"], starts, L), global_orient=go_c,
                            body_pose=ch.split(truth["bp"], starts, L), joints=j_c,
                            betas=truth["betas"].expand(N, -1).clone())
    pr = truth["pelvis_rest"].expand(N, 3).clone()
    return ch.transform_motion(motion, Rw, tw, pr), Rw, tw, pr


def _expected(truth, R0, t0):
    """The whole true motion in chunk 0's world."""
    pr = truth["pelvis_rest"]
    return dict(joints=apply_transform(R0, t0, truth["joints"]),
                transl=apply_transform(R0, t0, truth["transl"] + pr) - pr,
                go=apply_to_rotations(R0, truth["go"]), bp=truth["bp"])


def _check_merged(body, merged, exp, sl=slice(None), tol=1e-4):
    assert merged.num_chunks == 1
    assert float((merged.joints[0] - exp["joints"][sl]).abs().max()) < tol
    assert float((merged.transl[0] - exp["transl"][sl]).abs().max()) < tol
    assert float((merged.global_orient[0] - exp["go"][sl]).abs().max()) < tol
    assert float((merged.body_pose[0] - exp["bp"][sl]).abs().max()) < tol
    # the merged SMPL parameters pose the body model onto the expected joints
    out = body(betas=merged.betas[0], global_orient=merged.global_orient[0], body_pose=merged.body_pose[0],
               transl=merged.transl[0], return_vertices=False)
    assert float((out.joints[:, :22] - exp["joints"][sl]).abs().max()) < tol


@pytest.mark.parametrize("T,kind", [(40, "canonical"), (40, "random"), (85, "canonical"), (85, "random"), (90, "random")])
def test_stitch_reproduces_the_motion(body, T, kind):
    L, o = 25, 10
    truth = _true_motion(body, T)
    starts = ch.chunk_starts(T, L, o)
    assert len(starts) == {40: 2, 85: 5, 90: 6}[T]
    motion, Rw, tw, pr = _chunk_worlds(truth, starts, L, kind, seed=T)
    if kind == "canonical":  # every chunk starts at its own origin, like the fitter's
        assert torch.allclose(motion.joints[:, 0, 0, :2], torch.zeros(len(starts), 2, dtype=F64), atol=1e-12)
    merged, R, t = ch.stitch(motion, starts, T, pr)
    assert merged.length == T and R.shape == (len(starts), 3, 3) and t.shape == (len(starts), 3)
    assert torch.equal(R[0], torch.eye(3, dtype=F64)) and torch.equal(t[0], torch.zeros(3, dtype=F64))
    # R[i], t[i] = world_0 o world_i^-1
    R_exp = Rw[0] @ Rw.transpose(-1, -2)
    t_exp = tw[0] - (R_exp @ tw[..., None])[..., 0]
    assert torch.allclose(R, R_exp, atol=1e-9) and torch.allclose(t, t_exp, atol=1e-9)
    assert bool((t[:, 2] == 0).all())
    _check_merged(body, merged, _expected(truth, Rw[0], tw[0]))
    # "first" blending and float32 data reproduce it as well
    merged_f, _, _ = ch.stitch(motion, starts, None, pr, blend="first")
    _check_merged(body, merged_f, _expected(truth, Rw[0], tw[0]))
    m32 = ch.ChunkMotion(**{k: getattr(motion, k).float() for k in ("transl", "global_orient", "body_pose", "joints", "betas")})
    merged32, _, _ = ch.stitch(m32, starts, T, pr.float())
    assert merged32.transl.dtype == torch.float32
    _check_merged(body, merged32, _expected(truth, Rw[0], tw[0]))


def test_stitch_with_different_betas_per_chunk(body):
    # chunks that disagree on betas: merged betas are the mean, and transl follows the mean rest pelvis
    T, L = 40, 25
    truth = _true_motion(body, T, seed=3)
    starts = ch.chunk_starts(T, L, 10)
    motion, Rw, tw, pr = _chunk_worlds(truth, starts, L, "random", seed=9)
    betas = truth["betas"] + torch.tensor([[0.3], [-0.3]], dtype=F64) * torch.ones(10, dtype=F64)
    pr_new = body.rest_joints(betas)[:, 0]
    # the same pelvis trajectory with other betas: transl shifts by the change of rest pelvis
    transl = motion.transl + (pr - pr_new)[:, None]
    motion2 = ch.ChunkMotion(transl=transl, global_orient=motion.global_orient, body_pose=motion.body_pose,
                             joints=motion.joints, betas=betas)
    merged, _, _ = ch.stitch(motion2, starts, T, pr_new)
    assert torch.allclose(merged.betas[0], betas.mean(0))
    exp = _expected(truth, Rw[0], tw[0])
    pr_mean = body.rest_joints(merged.betas[0])[0]
    assert torch.allclose(pr_mean, pr_new.mean(0), atol=1e-12)  # J_rest_pelvis is linear in betas
    pelvis_exp = exp["transl"] + truth["pelvis_rest"]
    assert float((merged.transl[0] + pr_mean - pelvis_exp).abs().max()) < 1e-9


def test_hierarchical_stitching(body):
    """Stitch pairs of chunks, then the (unequal-length) stitched groups: same as stitching all."""
    T, L = 115, 25
    truth = _true_motion(body, T, seed=5)
    starts = ch.chunk_starts(T, L, 10)
    assert len(starts) == 7
    motion, Rw, tw, pr = _chunk_worlds(truth, starts, L, "canonical")
    groups = ch.group_starts(len(starts), 2)
    level = []
    for grp in groups:
        # as the fitter stitches a group (fitting/stitch.py merge_group): its chunks, their starts, their rest pelvis
        merged, R, t = ch.stitch([motion.select([g]) for g in grp], [starts[g] for g in grp], None, pr[grp])
        first = starts[grp[0]]
        assert merged.length == starts[grp[-1]] + L - first
        g0 = grp[0]
        _check_merged(body, merged, _expected(truth, Rw[g0], tw[g0]), slice(first, first + merged.length))
        assert torch.allclose(R[0], torch.eye(3, dtype=F64))
        level.append((merged, first))
    assert [m.length for m, _ in level] == [40, 40, 40, 25]
    pr_groups = torch.stack([pr[grp].mean(0) for grp in groups])
    final, R, t = ch.stitch([m for m, _ in level], [f for _, f in level], T, pr_groups)
    _check_merged(body, final, _expected(truth, Rw[0], tw[0]))
    flat, _, _ = ch.stitch(motion, starts, T, pr)
    assert float((final.joints - flat.joints).abs().max()) < 1e-9


class _ZeroPoseVAE:
    """A stand-in pose VAE for stitching: ``mu`` of axis-angle poses ``(T, 21, 3)`` -> zeros ``(T, 32)``."""

    def mu(self, aa):
        return torch.zeros(aa.shape[0], 32, dtype=aa.dtype)


def _sequence_state(body, T, seed=0):
    """A one-problem fit State of a known motion at the mean shape (betas 0) seen by a static and a
    moving camera (as the fitter holds it after initialization)."""
    m = builtin_motion(T, rng=np.random.default_rng(seed))
    m.betas = np.zeros(10)
    m = ground_motion(m, body, per_frame=True)
    betas, go, bp, transl = motion_tensors(m, dtype=F64)
    g = _gen(seed)
    R_static = rot.random_rotation((1,), generator=g, dtype=F64).expand(T, 3, 3)
    t_static = torch.tensor([0.3, -0.2, 6.0], dtype=F64).expand(T, 3)
    R_moving = rot.random_rotation((T,), generator=g, dtype=F64)
    t_moving = torch.randn(T, 3, generator=g, dtype=F64) + torch.tensor([0.0, 0.0, 5.0], dtype=F64)
    R_w2c, t_w2c = torch.stack([R_static, R_moving]), torch.stack([t_static, t_moving])
    return State(go[None], bp[None], torch.zeros(1, T, 32, dtype=F64), transl[None], betas[:1], R_w2c[None], t_w2c[None],
                 [0], [T]), torch.tensor([False, True])


def test_the_fitters_group_stitching_reproduces_motion_and_cameras(body):
    """``fitting/stitch.py`` as the fitter runs it: a sequence cut into chunks, each moved with its
    cameras into the ground frame of its own first frame, merges back into the sequence in chunk
    0's world; the static camera keeps one pose."""
    T, L = 40, 25
    seq, moving = _sequence_state(body, T)
    starts = ch.chunk_starts(T, L, 10)
    chunks = to_chunk_worlds(split_state(seq, starts, L), body)
    assert chunks.starts == starts and chunks.lengths == [L] * len(starts)
    merged, first, span = merge_group(chunks, list(range(len(starts))), moving, body, _ZeroPoseVAE())
    assert (first, span) == (0, T) and merged.starts == [0] and merged.lengths == [T]
    # expected: the whole sequence in chunk 0's world
    exp = to_chunk_worlds(seq, body)
    for k in ("global_orient", "body_pose", "transl", "R_w2c", "t_w2c"):
        assert float((getattr(merged, k) - getattr(exp, k)).abs().max()) < 1e-6, k
    assert float((merged.R_w2c[0, 0] - merged.R_w2c[0, 0, :1]).abs().max()) == 0.0  # one static pose
    # one stitching level of two groups: stacked, padded with each one's last frame, each in its own world
    T2 = 85
    seq2, moving2 = _sequence_state(body, T2, seed=1)
    starts2 = ch.chunk_starts(T2, L, 10)
    chunks2 = to_chunk_worlds(split_state(seq2, starts2, L), body)
    groups = ch.group_starts(len(starts2), 3)
    level = stitch_groups(chunks2, groups, moving2, body, _ZeroPoseVAE())
    singles = [merge_group(chunks2, g, moving2, body, _ZeroPoseVAE())[0] for g in groups]
    assert level.starts == [s.starts[0] for s in singles] and level.lengths == [s.lengths[0] for s in singles]
    padded = pad_states(singles)
    n = singles[-1].lengths[0]
    assert torch.equal(padded.transl[-1, n:], singles[-1].transl[0, -1:].expand(padded.transl.shape[1] - n, 3))
    assert torch.equal(level.body_pose, padded.body_pose)  # to_chunk_worlds moves the root and cameras only


def test_chain_to_first_joint_weights_and_errors():
    g = _gen(8)
    joints = torch.randn(40, 22, 3, generator=g, dtype=F64)
    starts = [0, 15]
    c = ch.split(joints, starts, 25)
    Rw, tw = _ground_rigid(g, (2,))
    c = apply_transform(Rw, tw, c)
    c_bad = c.clone()
    c_bad[1, :, 5:] += 1.0  # chunk 1 disagrees on joints 5..21
    w = torch.zeros(22, dtype=F64)
    w[:5] = 1.0
    R, t = ch.chain_to_first(c_bad, starts, joint_weights=w)
    R_exp = Rw[0] @ Rw[1].T
    assert torch.allclose(R[1], R_exp, atol=1e-10)
    R_u, _ = ch.chain_to_first(c_bad, starts)
    assert not torch.allclose(R_u[1], R_exp, atol=1e-4)
    with pytest.raises(ValueError, match="share no frame"):
        ch.chain_to_first(ch.split(joints, [0, 15], 15), [0, 15])
    with pytest.raises(ValueError, match="joint_weights"):
        ch.chain_to_first(c, starts, joint_weights=torch.ones(5))


def test_chunk_motion_validation_and_select():
    N, L = 3, 25
    m = ch.ChunkMotion(transl=torch.zeros(N, L, 3), global_orient=torch.eye(3).expand(N, L, 3, 3),
                       body_pose=torch.eye(3).expand(N, L, 21, 3, 3), joints=torch.zeros(N, L, 22, 3),
                       betas=torch.zeros(N, 10))
    assert m.num_chunks == 3 and m.length == 25
    assert m.select([0, 2]).num_chunks == 2 and m.select(1).num_chunks == 1 and m.select(slice(1, 3)).num_chunks == 2
    with pytest.raises(ValueError, match="body_pose"):
        ch.ChunkMotion(transl=m.transl, global_orient=m.global_orient, body_pose=torch.zeros(N, L, 23, 3, 3),
                       joints=m.joints, betas=m.betas)
    with pytest.raises(ValueError, match="betas"):
        ch.ChunkMotion(transl=m.transl, global_orient=m.global_orient, body_pose=m.body_pose, joints=m.joints,
                       betas=torch.zeros(2, 10))
    with pytest.raises(ValueError, match="pelvis_rest"):
        ch.transform_motion(m, torch.eye(3).expand(N, 3, 3), torch.zeros(N, 3), torch.zeros(N, 2))
    with pytest.raises(ValueError, match="num_frames"):
        ch.stitch(m, [0, 15, 30], 60, torch.zeros(N, 3))
    with pytest.raises(ValueError, match="chunk starts"):
        ch.stitch(m, [0, 15], None, torch.zeros(N, 3))


def test_transform_extrinsics_keeps_the_image():
    g = _gen(10)
    R, t = _ground_rigid(g, (2,))
    R_w2c = rot.random_rotation((2, 7), generator=g, dtype=F64)
    t_w2c = torch.randn(2, 7, 3, generator=g, dtype=F64)
    pts = torch.randn(2, 7, 5, 3, generator=g, dtype=F64)
    R2, t2 = ch.transform_extrinsics(R, t, R_w2c, t_w2c)
    pts2 = apply_transform(R, t, pts)
    cam1 = pts @ R_w2c.transpose(-1, -2) + t_w2c[..., None, :]
    cam2 = pts2 @ R2.transpose(-1, -2) + t2[..., None, :]
    assert torch.allclose(cam1, cam2, atol=1e-12)
