"""Body -> detector keypoints for every format, for a fake SMPL (its vertex ids) and the stand-in."""

import numpy as np
import pytest
import torch

from smartmocap.body.keypoints import KeypointRegressor
from smartmocap.body.model import load_body_model
from smartmocap.body.skeleton import PARENTS, SMPL_VERTEX_IDS
from smartmocap.geometry.rotations import axis_angle_to_matrix
from smartmocap.io.formats import FORMATS


def _fake_smpl_file(tmp_path, V):
    """A body-shaped fake SMPL: vertices spread around the stand-in's joints, SMPL's ids as landmarks."""
    rng = np.random.default_rng(0)
    sd = load_body_model("standin")
    J = sd.J_template.numpy().astype(np.float64)
    v = rng.normal(size=(V, 3)) * 0.02 + J[rng.integers(0, 24, V)]
    Jr = np.zeros((24, V))
    for j in range(24):
        Jr[j, j::24] = 1.0
    Jr[:, list(SMPL_VERTEX_IDS.values())] = 0.0
    Jr /= Jr.sum(1, keepdims=True)
    v += (J - Jr @ v)[np.arange(V) % 24]  # now the regressor gives the stand-in's joints
    for name, i in SMPL_VERTEX_IDS.items():  # put the landmark vertices where they belong
        v[i] = sd.v_template[sd.landmarks[name]].numpy()
    w = np.zeros((V, 24))
    w[np.arange(V), np.arange(V) % 24] = 1.0
    kt = np.stack([np.array(PARENTS), np.arange(24)])
    p = tmp_path / "SMPL_NEUTRAL.npz"
    np.savez(p, v_template=v, shapedirs=np.zeros((V, 3, 10)), posedirs=np.zeros((V, 3, 207)),
             J_regressor=Jr, weights=w, f=np.zeros((1, 3), int), kintree_table=kt)
    return p


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    p = _fake_smpl_file(tmp_path_factory.mktemp("smpl"), 6890)
    return {"smpl": load_body_model(p), "standin": load_body_model("standin")}


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@pytest.mark.parametrize("kind", ["smpl", "standin"])
def test_every_format_finite_and_left_right(models, kind, fmt):
    m = models[kind]
    reg = KeypointRegressor(m, fmt)
    I = torch.eye(3)
    j, p = m.joints_and_points(torch.zeros(10), I, I.expand(21, 3, 3), torch.zeros(3), reg.vertex_ids)
    kp = reg(j, p)
    names = FORMATS[fmt].names
    assert kp.shape == (len(names), 3) and torch.isfinite(kp).all(), reg.sources
    for k, name in enumerate(names):
        if name.startswith("left_"):
            assert kp[k, 0] > 0.02 and kp[names.index("right_" + name[5:]), 0] < -0.02, name
    # the body frame: nose forward of and above the neck-ish points, ankles low
    nose = kp[names.index("nose")]
    assert nose[2] > kp[names.index("left_shoulder"), 2] + 0.05
    assert nose[1] > kp[names.index("left_shoulder"), 1] > kp[names.index("left_ankle"), 1]
    for top in ("head_top", "head"):
        if top in names:
            assert kp[names.index(top), 1] > nose[1] + 0.05


def test_joint_and_combination_values(models):
    m = models["standin"]
    reg = KeypointRegressor(m, "BODY_25")
    g = torch.Generator().manual_seed(0)
    go = axis_angle_to_matrix(torch.randn(2, 3, generator=g))
    bp = axis_angle_to_matrix(0.3 * torch.randn(2, 21, 3, generator=g))
    out = m(torch.zeros(10), go, bp, torch.zeros(3))
    kp = reg(out.joints, out.vertices[:, reg.vertex_ids])
    n = FORMATS["BODY_25"].names
    assert torch.allclose(kp[:, n.index("left_knee")], out.joints[:, 4])
    assert torch.allclose(kp[:, n.index("mid_hip")], 0.5 * (out.joints[:, 1] + out.joints[:, 2]))
    assert torch.allclose(kp[:, n.index("nose")], out.vertices[:, m.landmarks["nose"]])
    assert kp.shape == (2, 25, 3)


def test_head_top_turns_with_the_head(models):
    m = models["standin"]
    reg = KeypointRegressor(m, "BODY_25B")
    I = torch.eye(3)
    bp = I.expand(21, 3, 3).clone()
    bp[14] = axis_angle_to_matrix(torch.tensor([0.0, 0.0, 0.8]))  # head (joint 15) tilts
    ht = FORMATS["BODY_25B"].names.index("head_top")
    a = reg(*m.joints_and_points(torch.zeros(10), I, I.expand(21, 3, 3), torch.zeros(3), reg.vertex_ids))
    b = reg(*m.joints_and_points(torch.zeros(10), I, bp, torch.zeros(3), reg.vertex_ids))
    assert b[ht, 0] < a[ht, 0] - 0.05  # rotating about +Z moves the top towards -X


def test_missing_landmarks_give_nan(tmp_path):
    m = load_body_model(_small(tmp_path))
    reg = KeypointRegressor(m, "BODY_25")
    assert len(reg.vertex_ids) == 0
    I = torch.eye(3)
    kp = reg(m(torch.zeros(10), I, I.expand(21, 3, 3), torch.zeros(3)).joints)
    n = FORMATS["BODY_25"].names
    assert torch.isnan(kp[n.index("nose")]).all() and torch.isfinite(kp[n.index("neck")]).all()
    assert reg.sources[n.index("nose")] == "none"


def _small(tmp_path):
    V = 48
    Jr = np.zeros((24, V))
    Jr[np.arange(V) % 24, np.arange(V)] = 0.5
    kt = np.stack([np.array(PARENTS), np.arange(24)])
    p = tmp_path / "small.npz"
    np.savez(p, v_template=np.random.default_rng(1).normal(size=(V, 3)), shapedirs=np.zeros((V, 3, 10)),
             posedirs=np.zeros((V, 3, 207)), J_regressor=Jr, weights=np.full((V, 24), 1 / 24),
             f=np.zeros((1, 3), int), kintree_table=kt)
    return p
