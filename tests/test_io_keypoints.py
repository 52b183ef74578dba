import json

import numpy as np
import pytest

from smartmocap.errors import InputError
from smartmocap.io.formats import FORMATS
from smartmocap.io.keypoints import (
    frame_id_from_name,
    read_keypoint_folder,
    read_openpose_json,
    write_openpose_json,
)


def _person(rng, K, scale=1.0):
    xy = rng.uniform(0, 1000, size=(K, 2)) * scale
    conf = rng.uniform(0.1, 1.0, size=(K, 1))
    return np.concatenate([xy, conf], 1).astype(np.float32)


def _raw(path, people_flat):
    path.write_text(json.dumps({"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": p} for p in people_flat]}))


@pytest.mark.parametrize("name", ["cam1_000000000012_keypoints.json", "cam01.0012.json", "12.json", "frame-0012_x.json"])
def test_frame_id_is_last_integer(name):
    assert frame_id_from_name(name) == 12


def test_frame_id_without_integer_names_the_file():
    with pytest.raises(InputError, match="keypoints.json.*no frame number"):
        frame_id_from_name("keypoints.json")


@pytest.mark.parametrize("fmt", sorted(FORMATS))
def test_every_format_round_trips(tmp_path, fmt):
    rng = np.random.default_rng(0)
    K = FORMATS[fmt].num_keypoints
    people = [_person(rng, K), _person(rng, K)]
    people[1][3] = 0.0  # an undetected point
    path = tmp_path / "cam_000000000007_keypoints.json"
    write_openpose_json(path, people)
    data = json.loads(path.read_text())
    assert data["version"] == 1.3 and data["people"][0]["person_id"] == [-1]
    assert data["people"][0]["face_keypoints_2d"] == [] and len(data["people"][0]["pose_keypoints_2d"]) == 3 * K
    back = read_openpose_json(path)
    assert len(back) == 2 and all(b.dtype == np.float32 and b.shape == (K, 3) for b in back)
    for a, b in zip(people, back):
        np.testing.assert_allclose(b, a, atol=1e-4)
    ids, ppf = read_keypoint_folder(tmp_path, fmt)
    assert ids.tolist() == [7] and len(ppf[0]) == 2


def test_write_zeroes_nan_and_unconfident_points(tmp_path):
    p = np.array([[np.nan, 2.0, 0.0], [5.0, 6.0, 0.0], [1.0, 2.0, 0.5]], dtype=np.float32)
    write_openpose_json(tmp_path / "a_1.json", [p])
    back = read_openpose_json(tmp_path / "a_1.json", 3)[0]
    np.testing.assert_array_equal(back, [[0, 0, 0], [0, 0, 0], [1, 2, 0.5]])


def test_empty_people_is_no_detection(tmp_path):
    write_openpose_json(tmp_path / "c_3.json", [])
    assert read_openpose_json(tmp_path / "c_3.json") == []
    _raw(tmp_path / "c_4.json", [[]])  # a person with no keypoints
    assert read_openpose_json(tmp_path / "c_4.json") == []


def test_folder_auto_detects_and_aligns_frames(tmp_path):
    rng = np.random.default_rng(1)
    for fid in (2, 0, 5):
        write_openpose_json(tmp_path / f"cam1_{fid:012d}_keypoints.json", [_person(rng, 17)])
    write_openpose_json(tmp_path / "cam1_000000000003_keypoints.json", [])
    (tmp_path / "notes.txt").write_text("ignored")
    ids, ppf = read_keypoint_folder(tmp_path)
    assert ids.tolist() == [0, 2, 3, 5] and [len(p) for p in ppf] == [1, 1, 0, 1]
    assert ppf[0][0].shape == (17, 3)
    ids, ppf = read_keypoint_folder(tmp_path, "COCO_17", frame_ids=[5, 1, 0])
    assert ids.tolist() == [5, 1, 0] and [len(p) for p in ppf] == [1, 0, 1]


@pytest.mark.parametrize("content, problem", [
    ("{not json", "invalid JSON"),
    ('{"people": [{"pose_keypoints_2d": [1, 2]}]}', "not a multiple of 3"),
    ('{"people": [{"pose_keypoints_2d": [1, NaN, 0.5]}]}', "NaN"),
    ('{"people": [{"pose_keypoints_2d": [1, 1e999, 0.5]}]}', "NaN or infinite"),
    ('{"people": [{"pose_keypoints_2d": [1, 2, -0.5]}]}', "negative confidence"),
    ('{"version": 1.3}', "no \\\"people\\\" list"),
    ('{"people": [{"pose_keypoints_2d": [1, 2, 1]}, {"pose_keypoints_2d": [1, 2, 1, 3, 4, 1]}]}', "person 1 has 2 keypoints, expected 1"),
])
def test_bad_file_names_the_file(tmp_path, content, problem):
    path = tmp_path / "cam_000000000001_keypoints.json"
    path.write_text(content)
    with pytest.raises(InputError, match=problem) as e:
        read_openpose_json(path)
    assert e.value.path == path and str(path) in str(e.value)


def test_folder_errors(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_keypoint_folder(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no .json files") as e:
        read_keypoint_folder(tmp_path / "empty")
    assert e.value.path == tmp_path / "empty"

    rng = np.random.default_rng(2)
    dup = tmp_path / "dup"
    dup.mkdir()
    write_openpose_json(dup / "cam_1.json", [_person(rng, 25)])
    write_openpose_json(dup / "cam_001.json", [_person(rng, 25)])
    with pytest.raises(InputError, match="frame 1 already read"):
        read_keypoint_folder(dup)


def test_folder_count_checks(tmp_path):
    rng = np.random.default_rng(3)
    write_openpose_json(tmp_path / "cam_0.json", [_person(rng, 25)])
    write_openpose_json(tmp_path / "cam_1.json", [_person(rng, 18)])
    with pytest.raises(InputError, match="18 keypoints per person, but cam_0.json has 25") as e:
        read_keypoint_folder(tmp_path)
    assert e.value.path == tmp_path / "cam_1.json"
    with pytest.raises(InputError, match="25 keypoints per person, but COCO_18 has 18") as e:
        read_keypoint_folder(tmp_path, "COCO_18")
    assert e.value.path == tmp_path / "cam_0.json"
    with pytest.raises(InputError, match="unknown keypoint format"):
        read_keypoint_folder(tmp_path, "MPII")

    odd = tmp_path / "odd"
    odd.mkdir()
    write_openpose_json(odd / "cam_0.json", [_person(rng, 20)])
    with pytest.raises(InputError, match="20 keypoints per person matches no supported format"):
        read_keypoint_folder(odd)
