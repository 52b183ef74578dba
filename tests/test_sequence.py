import json

import numpy as np
import pytest

from smartmocap.errors import InputError
from smartmocap.io.cameras_yaml import CameraSpec, SequenceConfig, write_cameras_yaml
from smartmocap.io.keypoints import write_openpose_json
from smartmocap.io.sequence import detection_rates, keypoint_file_name, load_sequence, write_sequence


def _cfg(fmt="BODY_25", names=("cam1", "cam2")):
    K = np.array([[1000.0, 0, 640], [0, 1000, 360], [0, 0, 1]])
    return SequenceConfig(fps=30.0, keypoint_format=fmt,
                          cameras={n: CameraSpec(n, (1280, 720), K, moving=(i == 1)) for i, n in enumerate(names)})


def _kp(C=2, T=6, K=25, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(100, 600, size=(C, T, K, 2))
    conf = rng.uniform(0.2, 1.0, size=(C, T, K, 1))
    return np.concatenate([xy, conf], -1).astype(np.float32)


def test_write_then_load_round_trip(tmp_path):
    kp = _kp()
    kp[0, 2, 5] = 0  # one undetected point
    kp[1, 4] = 0  # nobody in a frame
    ids = np.arange(10, 16)
    write_sequence(tmp_path, _cfg(), kp, ids)
    assert (tmp_path / "keypoints" / "cam1" / keypoint_file_name("cam1", 12)).name == "cam1_000000000012_keypoints.json"
    assert json.loads((tmp_path / "keypoints/cam2/cam2_000000000014_keypoints.json").read_text())["people"] == []
    seq = load_sequence(tmp_path)
    assert seq.camera_names == ["cam1", "cam2"] and seq.keypoint_format.name == "BODY_25" and seq.fps == 30.0
    assert seq.frame_ids.dtype == np.int64 and seq.frame_ids.tolist() == list(range(10, 16))
    assert seq.kp2d_obs.shape == (2, 6, 25, 3) and seq.kp2d_obs.dtype == np.float32
    np.testing.assert_allclose(seq.kp2d_obs, kp, atol=1e-4)
    assert seq.cameras["cam2"].moving and not seq.cameras["cam1"].moving
    assert seq.images_dir == {"cam1": None, "cam2": None} and seq.max_people == {"cam1": 1, "cam2": 1}
    per_cam, per_kp = detection_rates(seq)
    np.testing.assert_allclose(per_cam, [1.0, 5 / 6])
    assert per_kp.shape == (2, 25) and per_kp[0, 5] == pytest.approx(5 / 6) and per_kp[0, 4] == 1.0


def test_frames_matched_by_last_integer_and_missing_frames(tmp_path):
    write_cameras_yaml(tmp_path / "cameras.yaml", _cfg(None, ("a", "b")))
    rng = np.random.default_rng(1)
    person = lambda: np.concatenate([rng.uniform(0, 500, (18, 2)), np.ones((18, 1))], 1)  # noqa: E731
    (tmp_path / "keypoints/a").mkdir(parents=True)
    (tmp_path / "keypoints/b").mkdir(parents=True)
    a = {0: person(), 1: person(), 3: person()}  # frame 2 missing everywhere, 3 only in a
    for fid, p in a.items():
        write_openpose_json(tmp_path / f"keypoints/a/a_{fid:012d}_keypoints.json", [p])
    write_openpose_json(tmp_path / "keypoints/b/b01.0000.json", [])  # empty people
    write_openpose_json(tmp_path / "keypoints/b/b01.0001.json", [a[1] + [1, 1, 0]])
    (tmp_path / "images/a").mkdir(parents=True)
    seq = load_sequence(tmp_path)
    assert seq.keypoint_format.name == "COCO_18"
    assert seq.frame_ids.tolist() == [0, 1, 2, 3]  # the gap of the regular step is filled
    conf = seq.kp2d_obs[..., 2]
    assert conf[0].max(-1).tolist() == [1, 1, 0, 1] and conf[1].max(-1).tolist() == [0, 1, 0, 0]
    np.testing.assert_allclose(seq.kp2d_obs[1, 1, :, :2], a[1][:, :2] + 1, atol=1e-4)
    assert seq.images_dir["a"] == tmp_path / "images/a" and seq.images_dir["b"] is None


def test_sparse_frame_step_is_kept(tmp_path):
    write_sequence(tmp_path, _cfg(), _kp(T=3), np.array([0, 5, 15]))
    assert load_sequence(tmp_path).frame_ids.tolist() == [0, 5, 10, 15]


def test_distractor_is_tracked_out(tmp_path):
    C, T, K = 1, 20, 25
    rng = np.random.default_rng(2)
    tpl = rng.uniform([-0.25, -0.9], [0.25, 0.9], size=(K, 2))
    subj = np.zeros((C, T, K, 3), np.float32)
    dist = np.zeros((C, T, K, 3), np.float32)
    for t in range(T):
        subj[0, t, :, :2] = [300 + 3 * t, 400] + 250 * tpl
        subj[0, t, :, 2] = 0.8
        dist[0, t, :, :2] = [1000 - 2 * t, 400] + (320 if t % 5 == 0 else 180) * tpl
        dist[0, t, :, 2] = 0.95 if t % 5 == 0 else 0.5
    write_sequence(tmp_path, _cfg(names=("c",)), subj, np.arange(T), distractors=dist)
    seq = load_sequence(tmp_path)
    assert seq.max_people == {"c": 2}
    np.testing.assert_allclose(seq.kp2d_obs, subj, atol=1e-4)


def test_write_refuses_to_overwrite(tmp_path):
    write_sequence(tmp_path, _cfg(names=("a", "b")), _kp(), np.arange(6))
    with pytest.raises(InputError, match=r"already exists \(set overwrite to replace the sequence\)") as e:
        write_sequence(tmp_path, _cfg(names=("a",)), _kp(C=1, T=2), np.arange(2))
    assert "--" not in e.value.problem  # the library names its argument, not a CLI flag
    write_sequence(tmp_path, _cfg(names=("a",)), _kp(C=1, T=2), np.arange(2), overwrite=True)
    seq = load_sequence(tmp_path)  # the old camera b and frames 2..5 are gone
    assert seq.camera_names == ["a"] and seq.num_frames == 2
    with pytest.raises(ValueError, match="COCO_17 has 17"):
        write_sequence(tmp_path / "x", _cfg("COCO_17"), _kp(), np.arange(6))


def _good_sequence(tmp_path, fmt="BODY_25"):
    write_sequence(tmp_path, _cfg(fmt), _kp(), np.arange(6))
    return tmp_path


def _bad(kind, root):
    kp = root / "keypoints"
    if kind == "no yaml":
        (root / "cameras.yaml").unlink()
        return root / "cameras.yaml", "missing cameras.yaml"
    if kind == "camera without folder":
        for p in (kp / "cam2").iterdir():
            p.unlink()
        (kp / "cam2").rmdir()
        return kp / "cam2", "camera 'cam2' is in cameras.yaml but has no keypoint folder"
    if kind == "folder without camera":
        (kp / "cam3").mkdir()
        return kp / "cam3", "keypoint folder has no camera 'cam3' in cameras.yaml"
    if kind == "empty folder":
        for p in (kp / "cam2").iterdir():
            p.unlink()
        return kp / "cam2", "no .json files"
    if kind == "wrong count":
        f = kp / "cam2" / "cam2_000000000003_keypoints.json"
        write_openpose_json(f, [np.ones((17, 3))])
        return f, "17 keypoints per person, but BODY_25 has 25"
    if kind == "nan":
        f = kp / "cam1" / "cam1_000000000002_keypoints.json"
        f.write_text(json.dumps({"people": [{"pose_keypoints_2d": [float("nan")] * 75}]}))
        return f, "NaN"
    if kind == "non-positive focal":
        y = root / "cameras.yaml"
        y.write_text(y.read_text().replace("[1000.0, 0.0, 640.0]", "[0.0, 0.0, 640.0]", 1))
        return y, "camera 'cam1': non-positive focal length"
    if kind == "unknown format":
        y = root / "cameras.yaml"
        y.write_text(y.read_text().replace("BODY_25", "BODY_135"))
        return y, "unknown keypoint format 'BODY_135'"
    if kind == "mixed formats":
        y = root / "cameras.yaml"
        y.write_text(y.read_text().replace("keypoint_format: BODY_25\n", ""))
        for p in sorted((kp / "cam2").iterdir()):
            write_openpose_json(p, [np.ones((17, 3))])
        return kp / "cam2", "17 keypoints per person, but camera 'cam1' has 25"
    if kind == "nobody anywhere":
        for p in kp.glob("*/*.json"):
            write_openpose_json(p, [])
        return kp, "no person detected"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", [
    "no yaml", "camera without folder", "folder without camera", "empty folder", "wrong count", "nan",
    "non-positive focal", "unknown format", "mixed formats", "nobody anywhere",
])
def test_bad_sequence_names_the_file(tmp_path, kind):
    root = _good_sequence(tmp_path)
    path, problem = _bad(kind, root)
    with pytest.raises(InputError, match=problem) as e:
        load_sequence(root)
    assert e.value.path == path
