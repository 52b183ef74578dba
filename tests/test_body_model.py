"""BodyModel and loaders: SMPL .npz/.pkl (no chumpy), SMPL+H .npz, stand-in; numbers and errors."""

import pickle
import sys
import types

import numpy as np
import pytest
import scipy.sparse
import torch

from smartmocap.body.model import load_body_model
from smartmocap.body.skeleton import PARENTS
from smartmocap.errors import InputError
from smartmocap.geometry.rotations import axis_angle_to_matrix, random_rotation

SMPLH_PARENTS = list(PARENTS[:22]) + [
    20, 22, 23, 20, 25, 26, 20, 28, 29, 20, 31, 32, 20, 34, 35,
    21, 37, 38, 21, 40, 41, 21, 43, 44, 21, 46, 47, 21, 49, 50,
]


def fake_smpl(V=30, J=24, num_betas=10, seed=0, pose_scale=0.01):
    """Random-but-valid arrays in the SMPL (J=24) or SMPL+H (J=52) .npz layout."""
    rng = np.random.default_rng(seed)
    parents = PARENTS if J == 24 else SMPLH_PARENTS
    Jr = rng.random((J, V)) * (rng.random((J, V)) < 0.3) + 1e-3
    Jr /= Jr.sum(1, keepdims=True)
    w = rng.random((V, J)) ** 4
    w /= w.sum(1, keepdims=True)
    kt = np.stack([np.array(parents, dtype=np.int64), np.arange(J)]).astype(np.uint32)
    kt[0, 0] = 4294967295
    return {
        "v_template": rng.normal(size=(V, 3)) * 0.3,
        "shapedirs": rng.normal(size=(V, 3, num_betas)) * 0.01,
        "posedirs": rng.normal(size=(V, 3, (J - 1) * 9)) * pose_scale,
        "J_regressor": Jr,
        "weights": w,
        "f": rng.integers(0, V, size=(40, 3)).astype(np.uint32),
        "kintree_table": kt,
    }


def reference_forward(d, betas, R_local_full, transl):
    """Naive numpy SMPL over ALL joints of the file (hands included), for one body."""
    v = d["v_template"] + d["shapedirs"][..., : len(betas)] @ betas
    Jr = d["J_regressor"]
    J = Jr @ v
    v = v + d["posedirs"] @ (R_local_full[1:] - np.eye(3)).reshape(-1)
    parents = d["kintree_table"][0].astype(np.int64)
    n = len(J)
    G = np.zeros((n, 4, 4))
    for j in range(n):
        T = np.eye(4)
        T[:3, :3] = R_local_full[j]
        T[:3, 3] = J[j] - (J[parents[j]] if j else 0)
        G[j] = T if j == 0 else G[parents[j]] @ T
    Jp = G[:, :3, 3].copy()
    A = G.copy()
    A[:, :3, 3] -= np.einsum("jab,jb->ja", G[:, :3, :3], J)
    T = np.einsum("vj,jab->vab", d["weights"], A)
    vp = np.einsum("vab,vb->va", T[:, :3, :3], v) + T[:, :3, 3]
    return vp + transl, Jp + transl


def _pose(n_joints_full, seed):
    g = torch.Generator().manual_seed(seed)
    go = random_rotation((), generator=g).double()
    bp = axis_angle_to_matrix(0.4 * torch.randn(21, 3, generator=g, dtype=torch.float64))
    full = np.tile(np.eye(3), (n_joints_full, 1, 1))
    full[0], full[1:22] = go.numpy(), bp.numpy()
    return go, bp, full


@pytest.fixture
def smpl_npz(tmp_path):
    d = fake_smpl()
    p = tmp_path / "SMPL_NEUTRAL.npz"
    np.savez(p, **d)
    return p, d


def test_forward_matches_naive_smpl_including_pose_blend(smpl_npz):
    path, d = smpl_npz
    m = load_body_model(path).double()
    assert m.kind == "smpl" and m.num_betas == 10
    go, bp, full = _pose(24, 3)
    betas = np.linspace(-1, 1, 10)
    tr = np.array([0.1, -0.2, 0.3])
    out = m(torch.tensor(betas), go, bp, torch.tensor(tr))
    v_ref, j_ref = reference_forward(d, betas, full, tr)
    np.testing.assert_allclose(out.vertices.numpy(), v_ref, atol=1e-6)
    np.testing.assert_allclose(out.joints.numpy(), j_ref, atol=1e-6)


def test_smplh_npz_equals_full_52_joint_model(tmp_path):
    d = fake_smpl(V=40, J=52, num_betas=16, seed=1)
    p = tmp_path / "smplh" / "female" / "model.npz"
    p.parent.mkdir(parents=True)
    np.savez(p, **d)
    m = load_body_model(tmp_path, gender="female", num_betas=16).double()
    assert m.kind == "smplh" and m.num_betas == 16 and m.posedirs.shape == (40, 3, 189)
    go, bp, full = _pose(52, 4)
    betas = np.linspace(-1, 1, 16)
    out = m(torch.tensor(betas), go, bp, torch.zeros(3, dtype=torch.float64))
    v_ref, j_ref = reference_forward(d, betas, full, np.zeros(3))
    np.testing.assert_allclose(out.vertices.numpy(), v_ref, atol=1e-6)
    np.testing.assert_allclose(out.joints[:22].numpy(), j_ref[:22], atol=1e-6)
    np.testing.assert_allclose(out.joints[22:].numpy(), j_ref[[22, 37]], atol=1e-6)  # index1 joints


def test_zero_pose_gives_rest_joints_and_template():
    m = load_body_model("standin")
    I = torch.eye(3)
    out = m(torch.zeros(10), I, I.expand(21, 3, 3), torch.zeros(3))
    J_rest = np.load("smartmocap/assets/standin_neutral.npz")["J_rest"]
    np.testing.assert_allclose(out.joints.numpy(), J_rest, atol=1e-6)
    np.testing.assert_allclose(out.vertices.numpy(), m.v_template.numpy(), atol=1e-6)
    assert torch.allclose(out.R_global, I.expand(24, 3, 3))


def test_joints_follow_shape_and_height_is_monotonic():
    m = load_body_model("standin")
    I = torch.eye(3)
    heights, prev = [], None
    for b0 in (-2.0, -1.0, 0.0, 1.0, 2.0):
        betas = torch.zeros(10)
        betas[0] = b0
        out = m(betas, I, I.expand(21, 3, 3), torch.zeros(3))
        heights.append(float(out.vertices[:, 1].max() - out.vertices[:, 1].min()))
        assert torch.allclose(out.joints, m.rest_joints(betas), atol=1e-6)
        if prev is not None:
            assert float(out.joints[15, 1] - prev[15, 1]) > 0.01  # the head joint rises
        prev = out.joints
    assert all(b > a for a, b in zip(heights, heights[1:]))
    assert 1.5 < heights[0] < 1.65 < 1.75 < heights[-1] < 1.95


def test_root_rotation_rotates_everything_about_the_root(smpl_npz):
    m = load_body_model(smpl_npz[0]).double()
    g = torch.Generator().manual_seed(5)
    betas = torch.randn(10, generator=g, dtype=torch.float64)
    bp = axis_angle_to_matrix(0.3 * torch.randn(21, 3, generator=g, dtype=torch.float64))
    I = torch.eye(3, dtype=torch.float64)
    R = random_rotation((), generator=g).double()
    tr = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    a = m(betas, I, bp, tr)
    b = m(betas, R, bp, tr)
    root = a.joints[0]
    assert torch.allclose(b.joints[0], root)
    assert torch.allclose(b.joints, (a.joints - root) @ R.T + root, atol=1e-6)
    assert torch.allclose(b.vertices, (a.vertices - root) @ R.T + root, atol=1e-6)
    assert torch.allclose(b.R_global, R @ a.R_global, atol=1e-6)


def test_batch_dims_broadcast():
    m = load_body_model("standin")
    g = torch.Generator().manual_seed(6)
    betas = torch.randn(2, 1, 10, generator=g)
    go = random_rotation((2, 3), generator=g)
    bp = axis_angle_to_matrix(0.3 * torch.randn(2, 3, 21, 3, generator=g))
    tr = torch.randn(3, generator=g)
    out = m(betas, go, bp, tr)
    assert out.vertices.shape == (2, 3, m.num_vertices, 3) and out.joints.shape == (2, 3, 24, 3)
    assert out.R_global.shape == (2, 3, 24, 3, 3)
    one = m(betas[1, 0], go[1, 2], bp[1, 2], tr)
    assert torch.allclose(out.joints[1, 2], one.joints, atol=1e-5)
    assert torch.allclose(out.vertices[1, 2], one.vertices, atol=1e-5)
    assert m.rest_joints(betas).shape == (2, 1, 24, 3)


def test_joints_and_points_equals_forward(smpl_npz):
    for m in (load_body_model(smpl_npz[0]), load_body_model("standin")):
        g = torch.Generator().manual_seed(7)
        betas = torch.randn(4, 10, generator=g)
        go = random_rotation((4,), generator=g)
        bp = axis_angle_to_matrix(0.4 * torch.randn(4, 21, 3, generator=g))
        tr = torch.randn(4, 3, generator=g)
        ids = [3, 0, 17, 3]
        j, p = m.joints_and_points(betas, go, bp, tr, ids)
        out = m(betas, go, bp, tr)
        assert j.shape == (4, 22, 3) and p.shape == (4, 4, 3)
        assert torch.allclose(j, out.joints[:, :22], atol=1e-5)
        assert torch.allclose(p, out.vertices[:, ids], atol=1e-5)


class _FakeCh:
    """Pickled like a chumpy array: its state is a dict holding ``x``."""

    def __init__(self, x):
        self.x = x
        self._dirty_vars = set()


def _write_official_pkl(path, d):
    mod_ch, mod = types.ModuleType("chumpy.ch"), types.ModuleType("chumpy")
    Ch = type("Ch", (_FakeCh,), {"__module__": "chumpy.ch"})
    mod_ch.Ch = Ch
    mod.ch = mod_ch
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = mod, mod_ch
    try:
        obj = {
            "v_template": Ch(d["v_template"]), "shapedirs": Ch(d["shapedirs"]),
            "posedirs": d["posedirs"], "weights": Ch(d["weights"]),
            "J_regressor": scipy.sparse.csc_matrix(d["J_regressor"]),
            "f": d["f"], "kintree_table": d["kintree_table"], "bs_type": "lrotmin", "bs_style": "lbs",
            "J": Ch(d["J_regressor"] @ d["v_template"]),
        }
        with open(path, "wb") as fh:
            pickle.dump(obj, fh, protocol=2)
    finally:
        del sys.modules["chumpy"], sys.modules["chumpy.ch"]


def test_official_pkl_without_chumpy_equals_npz(tmp_path, smpl_npz):
    path_npz, d = smpl_npz
    pkl = tmp_path / "SMPL_MALE.pkl"
    _write_official_pkl(pkl, d)
    assert "chumpy" not in sys.modules
    assert b"chumpy.ch" in pkl.read_bytes()
    a = load_body_model(path_npz)
    b = load_body_model(tmp_path, gender="male")  # the directory convention picks SMPL_MALE.pkl
    assert "chumpy" not in sys.modules
    go, bp, _ = _pose(24, 8)
    args = (torch.ones(10), go.float(), bp.float(), torch.zeros(3))
    oa, ob = a(*args), b(*args)
    assert torch.equal(oa.vertices, ob.vertices) and torch.equal(oa.joints, ob.joints)
    assert torch.equal(a.faces, b.faces) and b.landmarks == {}


def test_num_betas_truncates_and_pads(smpl_npz):
    m5 = load_body_model(smpl_npz[0], num_betas=5)
    m16 = load_body_model(smpl_npz[0], num_betas=16)
    assert m5.num_betas == 5 and m16.num_betas == 16
    b = torch.linspace(-1, 1, 5)
    assert torch.allclose(m5.rest_joints(b), m16.rest_joints(b), atol=1e-6)
    with pytest.raises(ValueError, match="betas has 10 values"):
        m5.rest_joints(torch.zeros(10))


def test_errors_name_the_file(tmp_path, smpl_npz):
    with pytest.raises(InputError, match="does not exist") as e:
        load_body_model(tmp_path / "nope.npz")
    assert "nope.npz" in str(e.value)
    with pytest.raises(InputError, match="unknown gender"):
        load_body_model("standin", gender="other")
    with pytest.raises(InputError, match="no female body model"):
        load_body_model(tmp_path, gender="female")
    d = fake_smpl()
    bad = tmp_path / "bad.npz"
    np.savez(bad, **{k: v for k, v in d.items() if k != "weights"})
    with pytest.raises(InputError, match="missing key 'weights'") as e:
        load_body_model(bad)
    assert e.value.path == bad
    np.savez(bad, **{**d, "posedirs": d["posedirs"][..., :100]})
    with pytest.raises(InputError, match="'posedirs' has shape"):
        load_body_model(bad)
    np.savez(bad, **{**d, "J_regressor": d["J_regressor"][:20]})
    with pytest.raises(InputError, match="'J_regressor' has shape"):
        load_body_model(bad)
    kt = d["kintree_table"].copy()
    kt[0, 5] = 3
    np.savez(bad, **{**d, "kintree_table": kt})
    with pytest.raises(InputError, match="kinematic tree"):
        load_body_model(bad)
    junk = tmp_path / "junk.pkl"
    junk.write_bytes(b"not a pickle")
    with pytest.raises(InputError, match="cannot read") as e:
        load_body_model(junk)
    assert e.value.path == junk


def test_npz_with_an_object_key_loads_reading_only_the_model_arrays(tmp_path, smpl_npz):
    """SMPL+H files carry keys such as ``J_regressor_prior`` that need pickling: never decoded."""
    _, d = smpl_npz
    p = tmp_path / "with_object.npz"
    np.savez(p, **d, J_regressor_prior=np.array([{"sparse": True}, None], dtype=object),
             bs_style=np.array("lbs"))
    with pytest.raises(ValueError, match="allow_pickle"):  # the file really needs pickling
        np.load(p, allow_pickle=False)["J_regressor_prior"]
    m = load_body_model(p)
    ref = load_body_model(smpl_npz[0])
    assert m.kind == "smpl"
    for name, buf in ref.named_buffers():
        assert torch.equal(getattr(m, name), buf), name
    # an object array in a key the model needs is one clear InputError naming file and key
    bad = tmp_path / "object_weights.npz"
    np.savez(bad, **{**d, "weights": np.array([None] * 3, dtype=object)})
    with pytest.raises(InputError, match="'weights' cannot be read without pickling") as e:
        load_body_model(bad)
    assert e.value.path == bad
    # a missing key still lists every key of the file, unread ones included
    np.savez(bad, **{k: v for k, v in d.items() if k != "shapedirs"},
             J_regressor_prior=np.array([None], dtype=object))
    with pytest.raises(InputError, match="missing key 'shapedirs'.*J_regressor_prior"):
        load_body_model(bad)


def _float64_case(m, seed=11):
    g = torch.Generator().manual_seed(seed)
    betas = torch.randn(3, 10, generator=g, dtype=torch.float64)
    go = random_rotation((3,), generator=g).double()
    bp = axis_angle_to_matrix(0.4 * torch.randn(3, 21, 3, generator=g, dtype=torch.float64))
    tr = torch.randn(3, 3, generator=g, dtype=torch.float64)
    return betas, go, bp, tr


@pytest.mark.parametrize("spec", ["npz", "pkl", "standin"])
def test_float64_end_to_end(tmp_path, smpl_npz, spec):
    if spec == "npz":
        path = smpl_npz[0]
    elif spec == "pkl":
        path = tmp_path / "SMPL_NEUTRAL.pkl"
        _write_official_pkl(path, smpl_npz[1])
    else:
        path = "standin"
    m64 = load_body_model(path, dtype=torch.float64)
    m32 = load_body_model(path)
    assert m64.dtype == torch.float64 and m32.dtype == torch.float32
    assert all(b.dtype == torch.float64 for b in m64.buffers() if b.is_floating_point())
    assert m64.faces.dtype == torch.int64
    betas, go, bp, tr = _float64_case(m64)
    out = m64(betas, go, bp, tr)
    j, p = m64.joints_and_points(betas, go, bp, tr, [0, 5, 7])
    for t in (out.vertices, out.joints, out.R_global, j, p, m64.rest_joints(betas)):
        assert t.dtype == torch.float64
    out32 = m32(betas.float(), go.float(), bp.float(), tr.float())
    assert out32.vertices.dtype == torch.float32
    np.testing.assert_allclose(out.vertices.numpy(), out32.vertices.numpy(), atol=2e-5)
    np.testing.assert_allclose(out.joints.numpy(), out32.joints.numpy(), atol=2e-5)
    np.testing.assert_allclose(j.numpy(), out.joints[:, :22].numpy(), atol=1e-12)
    np.testing.assert_allclose(p.numpy(), out.vertices[:, [0, 5, 7]].numpy(), atol=1e-12)
    # float64 carries more than float32 can: equal to a float64 reference to 1e-12, not 1e-7
    if spec == "npz":
        _, d = smpl_npz
        full = np.tile(np.eye(3), (24, 1, 1))
        full[0], full[1:22] = go[0].numpy(), bp[0].numpy()
        v_ref, j_ref = reference_forward(d, betas[0].numpy(), full, tr[0].numpy())
        np.testing.assert_allclose(out.vertices[0].numpy(), v_ref, atol=1e-12)
        np.testing.assert_allclose(out.joints[0].numpy(), j_ref, atol=1e-12)
    with pytest.raises(ValueError, match="floating-point"):
        load_body_model(path, dtype=torch.int32)


def test_mixed_dtype_inputs_are_cast_to_the_model_dtype(smpl_npz):
    """Documented behaviour: inputs of any floating dtype are cast to the model's dtype."""
    m32 = load_body_model(smpl_npz[0])
    m64 = load_body_model(smpl_npz[0], dtype=torch.float64)
    betas, go, bp, tr = _float64_case(m64, seed=12)
    ref32 = m32(betas.float(), go.float(), bp.float(), tr.float())
    # float64 rotations (and the rest mixed) into a float32 model: float32 outputs, same numbers
    mixed = m32(betas, go, bp.float(), tr)
    assert mixed.vertices.dtype == torch.float32 and mixed.joints.dtype == torch.float32
    assert torch.equal(mixed.vertices, ref32.vertices) and torch.equal(mixed.joints, ref32.joints)
    j, p = m32.joints_and_points(betas.float(), go, bp, tr.float(), [1, 2])
    assert j.dtype == p.dtype == torch.float32
    assert torch.equal(j, ref32.joints[:, :22])
    # float32 inputs into a float64 model: float64 outputs, equal to the float64 call on the
    # same (float32-representable) values
    up = m64(betas.float(), go.float(), bp.float(), tr.float())
    same = m64(betas.float().double(), go.float().double(), bp.float().double(), tr.float().double())
    assert up.vertices.dtype == torch.float64 and torch.equal(up.vertices, same.vertices)
    # gradients flow back through the cast, in the input's own dtype
    go64 = go.clone().requires_grad_(True)
    m32(betas, go64, bp, tr).joints.sum().backward()
    assert go64.grad.dtype == torch.float64 and torch.isfinite(go64.grad).all() and go64.grad.abs().max() > 0
