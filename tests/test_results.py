import numpy as np
import pytest

from smartmocap.errors import InputError
from smartmocap.io.results import RESULT_KEYS, load_result, save_result


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _result(T=5, C=2, K=25, seed=0):
    rng = np.random.default_rng(seed)
    R = np.stack([np.stack([_rot_z(0.3 * c + (0.01 * t if c == 1 else 0)) for t in range(T)]) for c in range(C)])
    t = np.repeat(rng.normal(size=(C, 1, 3)), T, axis=1)
    t[1] += np.linspace(0, 1, T)[:, None]  # camera 1 moves
    kp3d = rng.normal(size=(T, K, 3))
    kp3d[:, 1] = np.nan  # no body counterpart
    return {
        "betas": rng.normal(size=10), "global_orient": rng.normal(size=(T, 3)),
        "body_pose": rng.normal(size=(T, 63)), "transl": rng.normal(size=(T, 3)),
        "joints": rng.normal(size=(T, 22, 3)), "keypoints3d": kp3d,
        "camera_names": ["cam1", "cam2"][:C], "K": np.tile(np.eye(3), (C, 1, 1)) * [1000, 1000, 1],
        "R_w2c": R, "t_w2c": t, "moving": np.array([False, True][:C]),
        "frame_ids": np.arange(3, 3 + T), "fps": 30.0,
    }


def test_round_trip_with_optional_and_extra_keys(tmp_path):
    res = _result()
    res["metrics"] = {"mpjpe_cm": 4.2, "scale": 1.01}
    res["kp2d_pred"] = np.zeros((2, 5, 25, 2))
    res["my_extra"] = np.arange(4)
    path = tmp_path / "result.npz"
    save_result(path, res)
    back = load_result(path)
    assert set(back) == set(res)
    for key, (kind, _) in RESULT_KEYS.items():
        if key == "fps":
            assert back["fps"] == 30.0 and isinstance(back["fps"], float)
            continue
        assert back[key].dtype.kind == kind, key
        if kind == "f":
            np.testing.assert_allclose(back[key], np.asarray(res[key], dtype=np.float32))  # NaNs stay NaN
        else:
            np.testing.assert_array_equal(back[key], res[key])
    assert back["camera_names"].tolist() == ["cam1", "cam2"] and back["betas"].dtype == np.float32
    assert back["frame_ids"].dtype == np.int64 and back["metrics"] == {"mpjpe_cm": 4.2, "scale": 1.01}
    np.testing.assert_array_equal(back["my_extra"], np.arange(4))
    assert not (tmp_path / "result.npz.tmp").exists()


def _edit(res, key, value):
    res[key] = value
    return res


@pytest.mark.parametrize("edit, problem", [
    (lambda r: _edit(r, "body_pose", np.zeros((5, 62))), r"key 'body_pose': shape \(5, 62\) does not match \(T, 63\)"),
    (lambda r: _edit(r, "transl", np.zeros((6, 3))), "key 'transl': T=6 .* but 'global_orient' has T=5"),
    (lambda r: _edit(r, "K", np.zeros((3, 3, 3))), "key 'K': C=3"),
    (lambda r: _edit(r, "joints", np.zeros((5, 24, 3))), "key 'joints': shape"),
    (lambda r: _edit(r, "betas", np.full(10, np.nan)), "key 'betas': NaN"),
    (lambda r: _edit(r, "moving", np.array([0, 1])), "key 'moving': dtype int64 where bool"),
    (lambda r: _edit(r, "fps", 0.0), "key 'fps': must be positive"),
    (lambda r: _edit(r, "camera_names", ["a", "a"]), "key 'camera_names': duplicates"),
    (lambda r: _edit(r, "R_w2c", r["R_w2c"] * 1.1), "key 'R_w2c': not rotation"),
    (lambda r: _edit(r, "moving", np.array([False, False])), "key 'R_w2c': a static camera's pose changes"),
    (lambda r: r.pop("fps") and r, r"missing key\(s\) \['fps'\]"),
])
def test_bad_result_names_file_and_key(tmp_path, edit, problem):
    path = tmp_path / "result.npz"
    with pytest.raises(InputError, match=problem) as e:
        save_result(path, edit(_result()))
    assert e.value.path == path and not path.exists()


def test_load_rejects_bad_file(tmp_path):
    good = _result()
    np.savez(tmp_path / "bad.npz", **{**good, "transl": np.zeros((5, 2))})
    with pytest.raises(InputError, match="key 'transl'") as e:
        load_result(tmp_path / "bad.npz")
    assert e.value.path == tmp_path / "bad.npz"
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a readable .npz"):
        load_result(tmp_path / "junk.npz")


def test_save_refuses_to_overwrite(tmp_path):
    path = tmp_path / "result.npz"
    save_result(path, _result())
    with pytest.raises(InputError, match=r"already exists \(set overwrite to replace it\)") as e:
        save_result(path, _result(seed=1))
    assert "--" not in e.value.problem  # the library names its argument, not a CLI flag
    save_result(path, _result(seed=1), overwrite=True)
    np.testing.assert_allclose(load_result(path)["betas"], _result(seed=1)["betas"].astype(np.float32))


def test_benchmark_results_splice_keeps_the_hand_written_text():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "update_results", Path(__file__).resolve().parent.parent / "benchmarks" / "update_results.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = "# R\n\nintro\n<!-- BEGIN t -->\nold table\n<!-- END t -->\nreading\n"
    out = mod.splice(text, "t", "new table\n")
    assert out == "# R\n\nintro\n<!-- BEGIN t -->\nnew table\n<!-- END t -->\nreading\n"
    assert mod.splice(out, "t", "new table") == out  # idempotent
    added = mod.splice("# R\n", "u", "x")
    assert added == "# R\n\n<!-- BEGIN u -->\nx\n<!-- END u -->\n"
    with pytest.raises(ValueError, match="no matching"):
        mod.splice("<!-- BEGIN t -->\nno end", "t", "x")
