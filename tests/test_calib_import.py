import cv2
import numpy as np
import pytest

from smartmocap.errors import InputError
from smartmocap.io.calib_import import import_intrinsics, read_calib_toml, read_easymocap_intri
from smartmocap.io.cameras_yaml import read_cameras_yaml


def _write_intri(path, cams, sizes=None):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.startWriteStruct("names", cv2.FILE_NODE_SEQ)
    for name in cams:
        fs.write("", name)
    fs.endWriteStruct()
    for name, (K, dist) in cams.items():
        fs.write(f"K_{name}", K)
        fs.write(f"dist_{name}", dist.reshape(1, -1))
        if sizes:
            fs.write(f"W_{name}", sizes[name][0])
            fs.write(f"H_{name}", sizes[name][1])
    fs.release()


def _cams():
    K1 = np.array([[1200.0, 0, 950], [0, 1190, 545], [0, 0, 1]])
    K2 = np.array([[800.0, 0, 330], [0, 805, 250], [0, 0, 1]])
    return {"01": (K1, np.array([0.1, -0.2, 0.001, 0.002, 0.05])), "02": (K2, np.array([0.0, 0.01, 0, 0, 0]))}


def test_read_easymocap_intri(tmp_path):
    cams = _cams()
    _write_intri(tmp_path / "intri.yml", cams)
    back = read_easymocap_intri(tmp_path / "intri.yml")
    assert list(back) == ["01", "02"]
    for name, (K, dist) in cams.items():
        np.testing.assert_array_equal(back[name][0], K)
        np.testing.assert_array_equal(back[name][1], dist)


def test_intri_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_easymocap_intri(tmp_path / "intri.yml")
    fs = cv2.FileStorage(str(tmp_path / "intri.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("K_a", np.eye(3))
    fs.release()
    with pytest.raises(InputError, match="'names' list"):
        read_easymocap_intri(tmp_path / "intri.yml")
    _write_intri(tmp_path / "intri.yml", {"a": (np.eye(2), np.zeros(5))})
    with pytest.raises(InputError, match="camera 'a': missing or malformed K_a") as e:
        read_easymocap_intri(tmp_path / "intri.yml")
    assert e.value.path == tmp_path / "intri.yml"


_TOML = """
[cam_1]
name = "front"
size = [ 1920.0, 1080.0,]
matrix = [ [ 1500.0, 0.0, 960.0,], [ 0.0, 1490.0, 540.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.1, 0.02, 0.001, -0.002,]
rotation = [ 0.1, -0.2, 0.3,]
translation = [ 0.5, 1.0, 3.0,]
fisheye = false

[cam_2]
name = "side"
size = [ 1280.0, 720.0,]
matrix = [ [ 900.0, 0.0, 640.0,], [ 0.0, 900.0, 360.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ 0.0, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 1.5707963267948966, 0.0,]
translation = [ 0.0, 0.0, 5.0,]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"""


def test_read_calib_toml(tmp_path):
    path = tmp_path / "Calib.toml"
    path.write_text(_TOML)
    cams = read_calib_toml(path)
    assert list(cams) == ["front", "side"]
    front, side = cams["front"], cams["side"]
    assert front.image_size == (1920, 1080) and side.image_size == (1280, 720) and not front.moving
    np.testing.assert_array_equal(front.K, [[1500, 0, 960], [0, 1490, 540], [0, 0, 1]])
    np.testing.assert_array_equal(front.dist, [-0.1, 0.02, 0.001, -0.002])
    np.testing.assert_allclose(front.R_w2c, cv2.Rodrigues(np.array([0.1, -0.2, 0.3]))[0], atol=1e-12)
    np.testing.assert_array_equal(front.t_w2c, [0.5, 1.0, 3.0])
    # a quarter turn about y: the world x axis becomes the camera's -z axis
    np.testing.assert_allclose(side.R_w2c @ [1.0, 0, 0], [0, 0, -1], atol=1e-12)


def test_calib_toml_errors(tmp_path):
    path = tmp_path / "Calib.toml"
    path.write_text(_TOML.replace("fisheye = false", "fisheye = true", 1))
    with pytest.raises(InputError, match=r"camera 'front' \(\[cam_1\]\): fisheye"):
        read_calib_toml(path)
    path.write_text(_TOML.replace("1500.0", "-1500.0"))
    with pytest.raises(InputError, match="camera 'front': non-positive focal length"):
        read_calib_toml(path)
    path.write_text("[metadata]\nadjusted = false\n")
    with pytest.raises(InputError, match="no camera tables"):
        read_calib_toml(path)
    path.write_text("[cam_1\n")
    with pytest.raises(InputError, match="invalid TOML"):
        read_calib_toml(path)


def test_import_intrinsics_creates_then_updates_only_with_overwrite(tmp_path):
    root = tmp_path / "seq"
    cams = _cams()
    _write_intri(tmp_path / "intri.yml", cams, sizes={"01": (1920, 1080), "02": (640, 480)})
    with pytest.raises(InputError, match="fps is required"):
        import_intrinsics(root, tmp_path / "intri.yml")
    import_intrinsics(root, tmp_path / "intri.yml", fps=25.0)
    cfg = read_cameras_yaml(root / "cameras.yaml")
    assert cfg.fps == 25.0 and list(cfg.cameras) == ["01", "02"]
    assert cfg.cameras["01"].image_size == (1920, 1080) and cfg.cameras["02"].image_size == (640, 480)
    np.testing.assert_array_equal(cfg.cameras["02"].K, cams["02"][0])

    # mark a camera as moving by hand, then re-import new intrinsics
    text = (root / "cameras.yaml").read_text()
    (root / "cameras.yaml").write_text(text.replace("moving: false", "moving: true", 1))
    before = (root / "cameras.yaml").read_text()
    K_new = cams["01"][0].copy()
    K_new[0, 0] = 1300.0
    cams["01"] = (K_new, cams["01"][1])
    _write_intri(tmp_path / "intri.yml", cams)  # no sizes this time: kept from cameras.yaml
    with pytest.raises(InputError, match="already exists"):
        import_intrinsics(root, tmp_path / "intri.yml")
    assert (root / "cameras.yaml").read_text() == before
    import_intrinsics(root, tmp_path / "intri.yml", overwrite=True)
    cfg = read_cameras_yaml(root / "cameras.yaml")
    assert cfg.fps == 25.0 and cfg.cameras["01"].K[0, 0] == 1300.0 and cfg.cameras["01"].moving
    assert cfg.cameras["01"].image_size == (1920, 1080)


def test_import_intrinsics_image_size_from_images_or_error(tmp_path):
    root = tmp_path / "seq"
    _write_intri(tmp_path / "intri.yml", {"c": (np.array([[500.0, 0, 100], [0, 500, 60], [0, 0, 1]]), np.zeros(5))})
    with pytest.raises(InputError, match="camera 'c': no image size"):
        import_intrinsics(root, tmp_path / "intri.yml", fps=30)
    (root / "images" / "c").mkdir(parents=True)
    cv2.imwrite(str(root / "images" / "c" / "000000.png"), np.zeros((120, 200, 3), np.uint8))
    cfg = import_intrinsics(root, tmp_path / "intri.yml", fps=30)
    assert cfg.cameras["c"].image_size == (200, 120)


def test_import_calib_toml(tmp_path):
    (tmp_path / "Calib.toml").write_text(_TOML)
    cfg = import_intrinsics(tmp_path / "seq", tmp_path / "Calib.toml", fps=60)
    back = read_cameras_yaml(tmp_path / "seq" / "cameras.yaml")
    assert list(back.cameras) == ["front", "side"] and back.fps == 60
    np.testing.assert_allclose(back.cameras["front"].R_w2c, cfg.cameras["front"].R_w2c)
