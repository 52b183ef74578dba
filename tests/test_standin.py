"""The generated stand-in: determinism, closed mesh, exact joint regression, left/right, shipped
asset, and the shape space (a PCA of the factor distribution, decorrelated)."""

import hashlib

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
            if k in ("shapedirs", "component_factors"):  # from an SVD: allow LAPACK's last bits
                scale = np.abs(gen[k]).max()
                np.testing.assert_allclose(shipped[k], gen[k], rtol=0, atol=1e-6 * scale,
                                           err_msg=f"shipped {k} differs: regenerate the asset")
            elif np.asarray(gen[k]).dtype.kind == "f":  # float sums: a numpy build may flip bits of near-zero values
                np.testing.assert_allclose(shipped[k], gen[k], rtol=0, atol=1e-9 * max(np.abs(gen[k]).max(), 1.0),
                                           err_msg=f"shipped {k} differs: regenerate the asset")
            else:
                assert np.array_equal(gen[k], shipped[k]), f"shipped {k} differs: regenerate the asset"
    assert STANDIN_PATH.stat().st_size < 1_000_000


# sha256 of the arrays of the asset shipped before the shape space became a PCA (issue #7):
# the mean body, its rig and its joints must never change, or imported clips and trained priors
# (all made with betas = 0) stop matching the body.
_TEMPLATE_SHA256 = {
    "v_template": "b49d25aff8f5d9d178dd9145bac90affc8b9008ba95db2a0a1aab36b70cd8d43",
    "J_regressor": "ff0cf0021edd0ed87a009f4f133b7bfa9eb4559682a047e55a70fd112f9f1973",
    "weights": "26de5f53c746cf23034a5f29ac756ab7e9676375d50fddd067a0bc15247d6a3d",
    "f": "5bba3772097872ef41ec94e799f4c1e85c8f6ed03dba230b5a7921cac00cb604",
    "J_rest": "fcf151535de31ca63dc29926e563a9aa009125a2990232ef90d4db9e7813ff70",
    "landmarks": "cf8b13620b6053df99a543cf5579253811372680ed6952642389bab849793c9c",
}


def test_template_and_rig_unchanged_since_the_pca_shape_space():
    with np.load(STANDIN_PATH) as z:
        for k, digest in _TEMPLATE_SHA256.items():
            assert hashlib.sha256(np.ascontiguousarray(z[k]).tobytes()).hexdigest() == digest, k
        assert z["v_template"].shape == (7894, 3) and z["f"].shape == (15720, 3)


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
    # PCA order: variances (squared column norms) strictly decreasing
    var = np.diag(G)
    assert np.all(np.diff(var) < 0), var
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


# ---------------------------------------------------------------------------------------------
# The shape space is the PCA of the factor distribution
# ---------------------------------------------------------------------------------------------
_STD = np.array([s for _, _, s in standin.FACTORS])
_MEASURES = ("shoulder_width", "hip_width", "arm_length", "leg_length", "torso_length",
             "head_height", "foot_length")


def _measure(J):
    """Linear-ish body measurements from rest joints ``(..., 24, 3)`` -> ``(..., 7)`` metres."""
    d = lambda a, b: np.linalg.norm(J[..., a, :] - J[..., b, :], axis=-1)  # noqa: E731
    return np.stack([d(16, 17), d(1, 2), d(16, 18) + d(18, 20), d(1, 4) + d(4, 7),
                     J[..., 12, 1] - J[..., 0, 1], J[..., 15, 1] - standin.FLOOR_Y, d(7, 10)], -1)


@pytest.fixture(scope="module")
def sampled_bodies():
    """Measurements of 20000 bodies GENERATED (not through the linear shape space) from factors
    drawn from the stated distribution (independent Gaussians)."""
    rng = np.random.default_rng(123)
    f = standin.mean_factors() + _STD * rng.standard_normal((20000, 10))
    return _measure(np.stack([standin.design_joints(x) for x in f]))


def _model_joints(shapedirs, betas):
    """Rest joints of ``betas (N, 10)`` through a shape space ``(V, 3, 10)`` and the stand-in's regressor."""
    with np.load(STANDIN_PATH) as z:
        Jr, vt = z["J_regressor"].astype(np.float64), z["v_template"].astype(np.float64)
    Jsd = np.einsum("jv,vcb->jcb", Jr, shapedirs.astype(np.float64))
    return Jr @ vt + np.einsum("nb,jcb->njc", betas, Jsd)


def test_isotropic_betas_reproduce_the_sampled_body_distribution(gen, sampled_bodies):
    """betas ~ N(0, I) through the model give the same measurement spreads and correlations
    as bodies generated from the factor distribution."""
    rng = np.random.default_rng(9)
    m = _measure(_model_joints(gen["shapedirs"], rng.standard_normal((20000, 10))))
    ref = sampled_bodies
    np.testing.assert_allclose(m.std(0) / ref.std(0), 1.0, atol=0.05)
    np.testing.assert_allclose(np.corrcoef(m.T), np.corrcoef(ref.T), atol=0.05)
    # the spreads themselves are plausible (cm): shoulder width ~2.5, arm ~3.3, head height ~8
    assert 2.0 < 100 * ref[:, 0].std() < 3.0 and 2.8 < 100 * ref[:, 2].std() < 3.8
    assert 7.0 < 100 * ref[:, 5].std() < 9.0


def test_no_single_beta_moves_a_measurement_by_more_than_its_spread(gen, sampled_bodies):
    """Decorrelated: the effects of the betas on a measurement add up in squares to its variance
    (so each |effect| <= 1 sd). The old Gram-Schmidt space moved shoulder width by 1.3 sd with
    beta_4 ("arm length") and its isotropic prior over-spread shoulder width by 60 %."""
    sd = sampled_bodies.std(0)
    e = np.eye(10)
    effect = (_measure(_model_joints(gen["shapedirs"], e)) - _measure(_model_joints(gen["shapedirs"], -e))) / 2
    ratio = effect / sd  # (beta, measure) in sd of the measurement
    assert np.abs(ratio).max() < 1.05, ratio
    np.testing.assert_allclose((ratio ** 2).sum(0), 1.0, atol=0.1)


def test_sampled_bodies_lie_in_the_shape_space_with_unit_variance_betas(gen):
    """Offsets of bodies generated from sampled factors (the full nonlinear generator): their
    part outside the 10 components is negligible and their betas have covariance ~ I."""
    rng = np.random.default_rng(5)
    vt = standin.build_mesh().vertices
    X = np.stack([(standin.build_mesh(standin.mean_factors() + _STD * rng.standard_normal(10)).vertices
                   - vt).reshape(-1) for _ in range(100)])
    S = gen["shapedirs"].reshape(-1, 10).astype(np.float64)
    B, *_ = np.linalg.lstsq(S, X.T, rcond=None)  # (10, 100)
    resid = X.T - S @ B
    assert (resid ** 2).sum() < 1e-3 * (X ** 2).sum()
    C = B @ B.T / B.shape[1]
    assert abs(np.trace(C) / 10 - 1.0) < 0.15, np.diag(C)
    assert np.abs(C - np.eye(10)).max() < 0.45, C


def test_components_follow_the_factors_and_joints_stay_designed(gen):
    """component k = the vertex derivative along the factor z-scores ``component_factors[k]``, and
    its regressed joints are the designed joints' derivative along the same factors."""
    W = gen["component_factors"].astype(np.float64)
    np.testing.assert_allclose(W @ W.T, np.eye(10), atol=1e-5)
    assert np.all(W[np.arange(10), np.abs(W).argmax(1)] > 0)
    assert W[0, 0] > 0.7  # the largest component is mostly height
    D = standin.factor_jacobian()
    np.testing.assert_allclose(gen["shapedirs"], np.einsum("vcf,kf->vck", D, W), atol=1e-6)
    Jsd = np.einsum("jv,vck->jck", gen["J_regressor"].astype(np.float64), gen["shapedirs"].astype(np.float64))
    f0, h = standin.mean_factors(), 1e-3
    for k in range(10):
        dJ = (standin.design_joints(f0 + h * _STD * W[k]) - standin.design_joints(f0 - h * _STD * W[k])) / (2 * h)
        np.testing.assert_allclose(Jsd[..., k], dJ, atol=2e-6)


def test_info_describes_the_pca_shape_space(tmp_path):
    from smartmocap.cli.body_model_cmd import shape_space_lines

    lines = shape_space_lines("standin")
    assert "PCA" in lines[0] and "height (1.7, 0.07)" in lines[0] and "belly (0, 0.025)" in lines[0]
    comps = [ln for ln in lines if ln.strip().startswith("beta_")]
    assert len(comps) == 10 and comps[0].split()[1:3] == ["+0.83", "height"]
    assert comps[8].split()[1:3] == ["+1.00", "belly"]
    # files without a documented shape space (SMPL, or anything unreadable) add nothing
    (tmp_path / "x.npz").write_bytes(b"junk")
    assert shape_space_lines(tmp_path / "x.npz") == [] and shape_space_lines(tmp_path / "none.npz") == []


def test_generate_command_config(tmp_path, monkeypatch, capsys):
    """body-model generate: --set step reaches the generator and <out stem>.yaml, which loads back
    with --config to an equal config; an unknown key is one line naming it."""
    import yaml

    from smartmocap import config
    from smartmocap.body.standin import StandinConfig
    from smartmocap.cli.body_model_cmd import GenerateConfig
    from smartmocap.cli.main import main

    for cls in (GenerateConfig, StandinConfig):
        assert all(config.field_docs(cls).values()), cls
    steps = []
    jacobian = standin.factor_jacobian
    monkeypatch.setattr(standin, "factor_jacobian", lambda step=0.01: steps.append(step) or jacobian(step))
    out = tmp_path / "s.npz"
    assert main(["body-model", "generate", "--out", str(out), "--set", "step=0.02"]) == 0
    assert steps == [0.02]
    stored = yaml.safe_load((tmp_path / "s.yaml").read_text())
    assert stored["step"] == 0.02 and stored["_standin"]["floor_y"] == standin.FLOOR_Y
    assert config.load(GenerateConfig, tmp_path / "s.yaml") == GenerateConfig(out=str(out), step=0.02)
    assert main(["body-model", "generate", "--config", str(tmp_path / "s.yaml")]) == 2  # no silent overwrite
    assert "--overwrite" in capsys.readouterr().err
    assert main(["body-model", "generate", "--config", str(tmp_path / "s.yaml"), "--overwrite"]) == 0
    assert steps == [0.02, 0.02]
    capsys.readouterr()
    assert main(["body-model", "generate", "--out", str(tmp_path / "t.npz"), "--set", "stpe=0.1"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "unknown config key 'stpe' (did you mean 'step'?)" in err
    assert main(["body-model", "generate", "--out", str(tmp_path / "t.npz"), "--set", "step=0"]) == 2
    assert "step must be in (0, 1]" in capsys.readouterr().err
    assert not (tmp_path / "t.npz").exists()
