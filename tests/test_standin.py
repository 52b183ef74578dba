"""The generated stand-in: determinism, closed mesh, exact joint regression, left/right, shipped asset."""

import numpy as np
import pytest
import torch
import trimesh

from smartmocap.body import standin
from smartmocap.body.model import STANDIN_PATH, load_body_model
from smartmocap.body.skeleton import JOINT_INDEX, LEFT_RIGHT_PAIRS, PARENTS


@pytest.fixture(scope="module")
def gen():
    return standin.generate_standin()


def test_deterministic_and_equals_shipped_asset(gen):
    again = standin.generate_standin()
    with np.load(STANDIN_PATH) as shipped:
        assert set(shipped.files) == set(gen)
        for k in gen:
            assert np.array_equal(gen[k], again[k]), k
            assert np.array_equal(gen[k], shipped[k]), f"shipped {k} differs: regenerate the asset"
    assert STANDIN_PATH.stat().st_size < 3_000_000


def test_layout(gen):
    V = len(gen["v_template"])
    assert 3000 <= V <= 8000
    assert gen["shapedirs"].shape == (V, 3, 10) and gen["posedirs"].shape == (V, 3, 207)
    assert gen["J_regressor"].shape == (24, V) and gen["weights"].shape == (V, 24)
    assert gen["v_template"].dtype == np.float32 and gen["f"].shape[1] == 3
    assert list(gen["kintree_table"][0][1:]) == list(PARENTS[1:])
    np.testing.assert_allclose(gen["weights"].sum(1), 1.0, atol=1e-5)
    np.testing.assert_allclose(gen["J_regressor"].sum(1), 1.0, atol=1e-5)
    assert gen["weights"].min() >= 0 and gen["J_regressor"].min() >= 0


def test_regressor_reproduces_designed_joints_for_every_shape(gen):
    J = gen["J_regressor"].astype(np.float64) @ gen["v_template"].astype(np.float64)
    np.testing.assert_allclose(J, gen["J_rest"], atol=1e-6)
    np.testing.assert_allclose(gen["J_rest"], standin.design_joints(), atol=1e-6)
    f = standin.mean_factors()
    f[0] += 0.1  # a 10 cm taller body, generated directly (not through the linear shape space)
    mesh = standin.build_mesh(f)
    np.testing.assert_allclose(mesh.J_regressor @ mesh.vertices, standin.design_joints(f), atol=1e-9)


def test_each_component_is_closed_and_outward(gen):
    tm = trimesh.Trimesh(gen["v_template"], gen["f"], process=False)
    comps = tm.split(only_watertight=False)
    assert len(comps) >= 10
    for c in comps:
        assert c.is_watertight and c.is_winding_consistent
        assert c.volume > 0


def test_left_right_and_frame(gen):
    J = gen["J_rest"]
    for l, r in LEFT_RIGHT_PAIRS:
        assert J[l, 0] > 0.03 and J[r, 0] < -0.03
        np.testing.assert_allclose(J[l] * [-1, 1, 1], J[r], atol=1e-6)
    lm = dict(zip(gen["landmark_names"].tolist(), gen["landmarks"].tolist()))
    v = gen["v_template"]
    for name in ("eye", "ear", "big_toe", "small_toe", "heel"):
        assert v[lm["left_" + name], 0] > 0.01 and v[lm["right_" + name], 0] < -0.01
    # facing +Z: nose in front of the ears, toes in front of the heels; Y up: head above feet
    assert v[lm["nose"], 2] > v[lm["left_ear"], 2] + 0.05
    assert v[lm["left_big_toe"], 2] > v[lm["left_heel"], 2] + 0.15
    assert J[JOINT_INDEX["head"], 1] > J[JOINT_INDEX["pelvis"], 1] > J[JOINT_INDEX["left_knee"], 1]
    # T-pose: arms out along +-X at shoulder height; feet on the floor
    assert J[JOINT_INDEX["left_wrist"], 0] > 0.6 and abs(J[JOINT_INDEX["left_wrist"], 1] - J[16, 1]) < 0.03
    assert abs(v[:, 1].min() - standin.FLOOR_Y) < 0.005
    assert 1.65 < v[:, 1].max() - v[:, 1].min() < 1.75


def test_shape_space_is_orthogonal_and_plausible(gen):
    S = gen["shapedirs"].reshape(-1, 10).astype(np.float64)
    G = S.T @ S
    off = G - np.diag(np.diag(G))
    assert np.abs(off).max() < 1e-4 * np.diag(G).max()
    m = load_body_model("standin")
    for k in range(10):
        for s in (-2.0, 2.0):
            b = torch.zeros(10)
            b[k] = s
            J = m.rest_joints(b).numpy()
            # a plausible body: the joints keep their vertical order and the legs stay long
            assert J[15, 1] > J[12, 1] > J[9, 1] > J[0, 1] > J[4, 1] > J[7, 1], (k, s)
            bones = np.linalg.norm(J[1:] - J[list(PARENTS[1:])], axis=1)
            base = np.linalg.norm(gen["J_rest"][1:] - gen["J_rest"][list(PARENTS[1:])], axis=1)
            assert np.all(bones > 0.6 * base) and np.all(bones < 1.5 * base), (k, s)
