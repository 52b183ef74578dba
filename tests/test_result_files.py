"""`io.result_files`: a result, its truth and its settings from what a user passes."""

from __future__ import annotations

import json

import pytest
import yaml

from smartmocap.errors import InputError
from smartmocap.io.result_files import result_file, result_settings, truth_file


def test_result_and_truth_files(tmp_path):
    fit, scene = tmp_path / "fit", tmp_path / "scene"
    fit.mkdir()
    scene.mkdir()
    (fit / "result.npz").write_bytes(b"")
    (scene / "gt.npz").write_bytes(b"")
    assert result_file(fit) == fit / "result.npz" and result_file(fit / "result.npz") == fit / "result.npz"
    assert truth_file(scene) == scene / "gt.npz"
    assert result_file(scene, scene_truth=True) == scene / "gt.npz"
    with pytest.raises(InputError, match="no result.npz in this folder"):
        result_file(scene)
    with pytest.raises(InputError, match="result file not found"):
        result_file(tmp_path / "nope.npz")
    (tmp_path / "r.txt").write_text("x")
    with pytest.raises(InputError, match=r"expected a result \.npz"):
        result_file(tmp_path / "r.txt")
    with pytest.raises(InputError, match="truth file not found"):
        truth_file(fit)


def test_settings_of_a_fit_and_of_a_scene(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    seq = tmp_path / "seq"
    seq.mkdir()
    fit = tmp_path / "runs" / "fit"
    fit.mkdir(parents=True)
    (fit / "config.yaml").write_text(yaml.safe_dump({"sequence": "../../seq", "body_model": "smpl.pkl"}))
    assert result_settings(fit / "result.npz") == {"sequence": str(fit / "../../seq"), "body_model": "smpl.pkl"}
    (fit / "config.yaml").write_text(yaml.safe_dump({"sequence": "moved"}))  # gone: summary.json's absolute path
    (fit / "summary.json").write_text(json.dumps({"sequence": str(seq)}))
    assert result_settings(fit / "result.npz") == {"sequence": str(seq)}
    scene = tmp_path / "scene"
    scene.mkdir()
    (scene / "cameras.yaml").write_text("fps: 30\n")
    (scene / "synth_config.yaml").write_text(yaml.safe_dump({"body_model": "standin"}))
    assert result_settings(scene / "gt.npz") == {"sequence": str(scene), "body_model": "standin"}
    (scene / "synth_config.yaml").write_text("- a list\n")
    with pytest.raises(InputError, match="must be a mapping"):
        result_settings(scene / "gt.npz")
