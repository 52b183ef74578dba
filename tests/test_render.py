"""OpenCV renderer, keypoint overlay and the body-model CLI."""

import numpy as np
import pytest
import yaml

from smartmocap.cli.main import main
from smartmocap.render.painter import draw_keypoints, render_mesh

K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])


def _square(z, half=0.5):
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    f = np.array([[0, 2, 1], [0, 3, 2]])  # normals towards the camera (-z)
    return v, f


def test_render_fills_projection_with_shading_and_background():
    v, f = _square(2.0)
    img = render_mesh(v, f, K, (100, 100), color=(1.0, 0.0, 0.0), background=(0, 0, 255))
    assert img.shape == (100, 100, 3) and img.dtype == np.uint8
    # the square spans +-25 px around the centre
    assert img[50, 50, 0] > 100 and img[50, 50, 2] == 0
    assert tuple(img[5, 5]) == (0, 0, 255) and tuple(img[50, 90]) == (0, 0, 255)
    # back faces are culled: the reversed square is invisible
    img2 = render_mesh(v, f[:, ::-1], K, (100, 100))
    assert (img2 == 255).all()


def test_painter_order_and_world_camera():
    near_v, near_f = _square(2.0, 0.2)
    far_v, far_f = _square(4.0, 2.0)
    v = np.concatenate([far_v, near_v])
    faces = np.concatenate([far_f, near_f + 4])
    # colour by component via two renders: the near one must cover the centre
    img = render_mesh(v, faces, K, (100, 100))
    centre_only_near = render_mesh(near_v, near_f, K, (100, 100))
    assert np.array_equal(img[50, 50], centre_only_near[50, 50])
    # world-to-camera: a camera moved by +1 along x sees the square shifted left by 50 px
    R, t = np.eye(3), np.array([-1.0, 0.0, 0.0])
    shifted = render_mesh(near_v, near_f, K, (100, 100), R, t)
    assert (shifted[50, 50] == 255).all() and (shifted[50, 0] != 255).any()


def test_draw_keypoints_uses_format():
    img = np.zeros((60, 60, 3), np.uint8)
    kp = np.zeros((17, 3))
    kp[:, :2] = 30
    kp[5] = [10, 10, 1.0]  # left shoulder
    kp[7] = [50, 10, 1.0]  # left elbow: edge (5, 7) exists in COCO_17
    out = draw_keypoints(img, kp, "COCO_17")
    assert out[10, 30].any() and not img.any()  # the edge is drawn, the input untouched
    assert not out[30, 30].any()  # zero-confidence points are skipped
    with pytest.raises(ValueError, match="17 keypoints"):
        draw_keypoints(img, kp[:5], "COCO_17")


def test_cli_render_info_generate(tmp_path, capsys):
    out = tmp_path / "body.png"
    assert main(["body-model", "render", "--out", str(out), "--pose", "walk", "--size", "128",
                 "--betas", "1", "-1", "--keypoints", "BODY_25"]) == 0
    import cv2

    img = cv2.imread(str(out))
    assert img.shape == (128, 256, 3) and (img < 250).any(axis=2).mean() > 0.03
    cfg = yaml.safe_load((tmp_path / "body.yaml").read_text())
    assert cfg["pose"] == "walk" and cfg["betas"] == [1.0, -1.0]
    assert main(["body-model", "render", "--out", str(out)]) == 2  # no silent overwrite
    assert "--overwrite" in capsys.readouterr().err
    assert main(["body-model", "info"]) == 0
    text = capsys.readouterr().out
    assert "vertices:" in text and "left_wrist" in text
    npz = tmp_path / "s.npz"
    assert main(["body-model", "generate", "--out", str(npz)]) == 0
    with np.load(npz) as a:
        assert a["J_regressor"].shape[0] == 24
    assert (tmp_path / "s.yaml").exists()
