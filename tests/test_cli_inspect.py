import json

import numpy as np
import pytest

from smartmocap.cli.main import main
from smartmocap.io.cameras_yaml import CameraSpec, SequenceConfig
from smartmocap.io.results import save_result
from smartmocap.io.sequence import write_sequence


def _sequence(root, T=8):
    K = np.array([[1000.0, 0, 640], [0, 1000, 360], [0, 0, 1]])
    cfg = SequenceConfig(fps=30.0, keypoint_format="COCO_17", cameras={
        "left": CameraSpec("left", (1280, 720), K),
        "phone": CameraSpec("phone", (720, 1280), np.array([[900.0, 0, 360], [0, 900, 640], [0, 0, 1]]), moving=True),
    })
    rng = np.random.default_rng(0)
    kp = np.concatenate([rng.uniform(100, 600, (2, T, 17, 2)), np.full((2, T, 17, 1), 0.9)], -1)
    kp[1, :6] = 0  # the phone sees the subject in 2 of 8 frames
    kp[0, :4, 0, 2] = 0  # the left camera misses the nose in half the frames
    write_sequence(root, cfg, kp, np.arange(100, 100 + T))
    return root


def test_inspect_sequence_text(tmp_path, capsys):
    root = _sequence(tmp_path / "seq")
    assert main(["inspect", str(root)]) == 0
    out = capsys.readouterr().out
    assert "8 (ids 100..107) at 30 fps" in out and "COCO_17 (17 keypoints)" in out
    assert "left   1280x720  f=1000.0,1000.0  static  detected 100.0%" in out
    assert "phone  720x1280  f=900.0,900.0  moving  detected  25.0%" in out
    nose = next(line for line in out.splitlines() if line.strip().startswith("nose"))
    assert nose.split()[1:] == ["50.0", "25.0"]
    assert "warning: camera phone: subject detected in only 25% of frames" in out


def test_inspect_sequence_json(tmp_path, capsys):
    root = _sequence(tmp_path / "seq")
    assert main(["inspect", str(root), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["kind"] == "sequence" and s["num_frames"] == 8 and s["frame_range"] == [100, 107]
    assert s["fps"] == 30.0 and s["keypoint_format"] == "COCO_17"
    assert [c["name"] for c in s["cameras"]] == ["left", "phone"]
    assert s["cameras"][1]["moving"] and s["cameras"][1]["image_size"] == [720, 1280]
    assert s["cameras"][1]["detection_rate"] == 0.25
    assert s["keypoint_detection_rate"]["nose"] == {"left": 0.5, "phone": 0.25}


def test_inspect_problem_is_one_line_error(tmp_path, capsys):
    root = _sequence(tmp_path / "seq")
    (root / "keypoints" / "extra").mkdir()
    assert main(["inspect", str(root)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error: ") and "keypoints/extra" in err
    assert main(["inspect", str(tmp_path / "nothing")]) == 2
    assert "sequence folder does not exist" in capsys.readouterr().err
    assert main(["inspect", str(tmp_path / "result.npz")]) == 2
    assert "result.npz: result file not found" in capsys.readouterr().err


def test_inspect_result(tmp_path, capsys):
    T, C = 4, 1
    res = {
        "betas": np.zeros(10), "global_orient": np.zeros((T, 3)), "body_pose": np.zeros((T, 63)),
        "transl": np.zeros((T, 3)), "joints": np.zeros((T, 22, 3)), "keypoints3d": np.zeros((T, 25, 3)),
        "camera_names": ["cam1"], "K": np.eye(3)[None], "R_w2c": np.tile(np.eye(3), (C, T, 1, 1)),
        "t_w2c": np.zeros((C, T, 3)), "moving": np.array([False]), "frame_ids": np.arange(T), "fps": 25.0,
    }
    save_result(tmp_path / "result.npz", res)
    assert main(["inspect", str(tmp_path / "result.npz")]) == 0
    out = capsys.readouterr().out
    assert "frames    4 (ids 0..3) at 25 fps" in out and "cam1 (static)" in out
    assert "R_w2c          (1, 4, 3, 3)" in out
    assert main(["inspect", str(tmp_path / "result.npz"), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["kind"] == "result" and s["num_frames"] == 4 and s["keys"]["joints"] == [4, 22, 3]


def test_inspect_help(capsys):
    with pytest.raises(SystemExit) as e:
        main(["inspect", "--help"])
    assert e.value.code == 0 and "--json" in capsys.readouterr().out


def test_inspect_warns_when_keypoints_leave_the_image(tmp_path, capsys):
    root = _sequence(tmp_path / "seq")
    y = root / "cameras.yaml"
    y.write_text(y.read_text().replace("image_size: [1280, 720]", "image_size: [1280, 400]"))
    assert main(["inspect", str(root), "--json"]) == 0
    warnings = json.loads(capsys.readouterr().out)["warnings"]
    assert any(w.startswith("camera left:") and "outside the 1280x400 image" in w for w in warnings)
    assert not any(w.startswith("camera phone:") and "outside" in w for w in warnings)
