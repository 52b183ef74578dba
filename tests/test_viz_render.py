"""`smartmocap render overlay|scene` on a tiny synthetic scene whose truth (gt.npz, result.npz schema) is the result."""

from __future__ import annotations

import re
import shutil

import cv2
import numpy as np
import pytest

from smartmocap.cli.main import main
from smartmocap.errors import InputError
from smartmocap.io.formats import get_format
from smartmocap.viz.overlay import (
    CANVAS_RGB,
    OverlayConfig,
    body_vertices,
    load_context,
    overlay_frame,
    parse_frames,
    plan_overlay,
    reprojections,
)
from smartmocap.viz.scene3d import CAMERA_PALETTE, TRUTH_LINE_RGB, SceneConfig, plan_scene

FRAMES = 12
BODY = ["neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder", "left_elbow", "left_wrist", "mid_hip",
        "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from smartmocap.synth.scene import SynthConfig, make_scene

    out = tmp_path_factory.mktemp("viz") / "scene"
    make_scene(SynthConfig(out=str(out), rig="phones", frames=FRAMES), progress=False)
    return out


def _rgb(path):
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


def test_overlay_puts_the_mesh_where_the_truth_keypoints_are(scene):
    ctx = load_context(scene / "gt.npz")
    r = ctx.result
    assert ctx.sequence == scene and ctx.image_sizes.tolist() == [[1920, 1080]] * 4 and ctx.fmt.name == "BODY_25"
    rows = [2, 9]
    verts, faces = body_vertices(r, ctx.body_model, rows)
    ids = [get_format("BODY_25").index(n) for n in BODY]
    rep = reprojections(ctx)
    inside, total = 0, 0
    for c in range(4):
        for i, t in enumerate(rows):
            img, frag = overlay_frame(verts[i], faces, r["K"][c], r["R_w2c"][c, t], r["t_w2c"][c, t], (1920, 1080))
            mask = frag.full("mask")
            uv = r["kp2d_clean"][c, t][ids]
            vis = r["visible"][c, t][ids]
            px = np.round(uv[vis]).astype(int)
            total += len(px)
            hit = mask[px[:, 1], px[:, 0]]
            inside += int(hit.sum())
            drawn = np.abs(img[px[hit, 1], px[hit, 0]].astype(int) - CANVAS_RGB).sum(-1)
            assert (drawn > 20).all()  # the mesh is visible there, over the neutral canvas
            assert (img[~mask] == CANVAS_RGB).all(-1).mean() > 0.99  # and only there (plus its outline)
            # the reprojected keypoints (keypoints3d projected) are the truth's clean 2D keypoints
            assert np.allclose(rep[c, t][ids][vis], uv[vis], atol=0.05)
    assert total > 80 and inside / total >= 0.9, (inside, total)


def test_overlay_cli_writes_frames_and_videos_and_refuses_to_overwrite(scene, tmp_path, capsys):
    out = tmp_path / "ov"
    args = ["render", "overlay", str(scene / "gt.npz"), "--out", str(out), "--frames", "1:4", "--workers", "1",
            "--max-side", "480", "--no-progress"]
    assert main(args) == 0
    for cam in ("cam1", "cam2", "cam3", "cam4"):
        pngs = sorted((out / cam).glob("*.png"))
        assert [p.name for p in pngs] == [f"{cam}_{f:06d}.png" for f in (1, 2, 3)]
        assert _rgb(pngs[0]).shape == (270, 480, 3)
        cap = cv2.VideoCapture(str(out / f"{cam}.mp4"))
        assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 3
        cap.release()
    img = _rgb(out / "cam1" / "cam1_000002.png")
    assert ((img[..., 0].astype(int) - img[..., 2]) > 40).mean() > 0.002  # the orange mesh is there
    from smartmocap import config

    assert config.load(OverlayConfig, out / "overlay_config.yaml").frames == "1:4"  # the resolved config loads back
    before = (out / "cam1" / "cam1_000001.png").stat().st_mtime_ns
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "--overwrite" in err
    assert (out / "cam1" / "cam1_000001.png").stat().st_mtime_ns == before
    # --overwrite replaces this command's own files only
    (out / "notes.txt").write_text("keep")
    assert main([*args[:5], "--frames", "0:1", "--cameras", "cam2", "--no-video", "--workers", "1", "--no-progress",
                 "--overwrite"]) == 0
    assert [p.name for p in (out / "cam2").glob("*.png")] == ["cam2_000000.png"] and not (out / "cam2.mp4").exists()
    assert (out / "notes.txt").read_text() == "keep" and (out / "cam1" / "cam1_000001.png").exists()


def test_overlay_draws_over_the_sequence_images(scene, tmp_path):
    seq = tmp_path / "seq"
    (seq / "images" / "cam3").mkdir(parents=True)
    shutil.copy(scene / "cameras.yaml", seq / "cameras.yaml")
    cv2.imwrite(str(seq / "images" / "cam3" / "frame_000005.jpg"), np.full((1080, 1920, 3), (200, 30, 30), np.uint8))
    cfg = OverlayConfig(result=str(scene / "gt.npz"), sequence=str(seq), out=str(tmp_path / "o"), cameras=["cam3"],
                        frames="4:6", video=False, max_side=320, progress=False, workers=1)
    from smartmocap.viz.overlay import render_overlays

    render_overlays(cfg)
    with_image = _rgb(tmp_path / "o" / "cam3" / "cam3_000005.png")
    without = _rgb(tmp_path / "o" / "cam3" / "cam3_000004.png")
    assert np.abs(with_image[-3, 3].astype(int) - (30, 30, 200)).max() < 25  # the image (BGR file) behind the mesh
    assert (without[-3, 3] == CANVAS_RGB).all()  # no image for frame 4: the canvas


def test_worker_processes_draw_the_same_pictures(scene, tmp_path):
    from smartmocap.viz.overlay import render_overlays

    common = dict(result=str(scene / "gt.npz"), cameras=["cam1", "cam4"], frames="5:7", video=False, max_side=320,
                  progress=False)
    render_overlays(OverlayConfig(out=str(tmp_path / "one"), workers=1, **common))
    render_overlays(OverlayConfig(out=str(tmp_path / "two"), workers=2, **common))
    for cam in ("cam1", "cam4"):
        for fid in (5, 6):
            name = f"{cam}/{cam}_{fid:06d}.png"
            assert np.array_equal(_rgb(tmp_path / "one" / name), _rgb(tmp_path / "two" / name)), name


def _near(img: np.ndarray, rgb) -> int:
    """Pixels of ``img`` (below the caption strip, above the colour bars) within 40 of ``rgb``."""
    return int((np.abs(img[40:-40].astype(int) - np.asarray(rgb)).sum(-1) < 40).sum())


def test_scene_render_shows_the_coloured_frusta_and_the_truth(scene, tmp_path):
    from smartmocap.io.results import load_result, save_result

    est = dict(load_result(scene / "gt.npz"))
    est["t_w2c"] = est["t_w2c"] + np.float32([0.4, 0.0, 0.3])  # an "estimate" whose cameras are off the truth's
    (tmp_path / "fit").mkdir()
    save_result(tmp_path / "fit" / "result.npz", est)
    out = tmp_path / "sc"
    assert main(["render", "scene", str(tmp_path / "fit"), "--gt", str(scene), "--out", str(out), "--frames", "0:2",
                 "--size", "480", "320", "--view", "fixed", "--no-progress"]) == 0
    frames = sorted((out / "frames").glob("scene_*.png"))
    assert [p.name for p in frames] == ["scene_000000.png", "scene_000001.png"]
    cap = cv2.VideoCapture(str(out / "scene.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 2
    img = _rgb(frames[0])
    assert img.shape == (320, 480, 3)
    for c in range(4):  # every estimated camera's frustum in its own colour, and the truth's beside them
        assert _near(img, CAMERA_PALETTE[c]) > 10, c
    assert _near(img, TRUTH_LINE_RGB) > 30
    assert "gt:" in (out / "scene_config.yaml").read_text()
    before = frames[0].stat().st_mtime_ns
    assert main(["render", "scene", str(tmp_path / "fit"), "--out", str(out), "--no-progress"]) == 2  # not replaced
    assert frames[0].stat().st_mtime_ns == before
    # the estimate alone, as a skeleton, orbiting
    out2 = tmp_path / "sc2"
    assert main(["render", "scene", str(scene / "gt.npz"), "--out", str(out2), "--frames", "3", "--size", "480", "320",
                 "--skeleton", "--no-video", "--no-progress"]) == 0
    img2 = _rgb(out2 / "frames" / "scene_000003.png")
    for c in range(4):
        assert _near(img2, CAMERA_PALETTE[c]) > 10, c
    assert _near(img2, TRUTH_LINE_RGB) == 0


def test_bad_inputs_are_refused_before_any_work(scene, tmp_path, capsys):
    missing = tmp_path / "no_such_fit"
    assert main(["render", "overlay", str(missing)]) == 2
    assert str(missing) in capsys.readouterr().err
    with pytest.raises(InputError, match=re.escape(str(missing))):
        plan_scene(SceneConfig(result=str(missing)))
    missing.mkdir()
    with pytest.raises(InputError, match="no result.npz"):
        plan_overlay(OverlayConfig(result=str(missing)))
    with pytest.raises(InputError, match="nope"):
        plan_overlay(OverlayConfig(result=str(scene / "gt.npz"), cameras=["nope"], out=str(tmp_path / "x")))
    with pytest.raises(InputError, match="truth file not found"):
        plan_scene(SceneConfig(result=str(scene / "gt.npz"), gt=str(tmp_path / "none.npz")))
    with pytest.raises(InputError, match="selects no frame"):
        plan_overlay(OverlayConfig(result=str(scene / "gt.npz"), frames="50:60", out=str(tmp_path / "x")))
    assert not (tmp_path / "x").exists()


def test_frame_selection():
    assert parse_frames(":", 5) == [0, 1, 2, 3, 4]
    assert parse_frames("1:4", 10) == [1, 2, 3]
    assert parse_frames("2:", 10, every=3) == [2, 5, 8]
    assert parse_frames(":-8", 10) == [0, 1]
    assert parse_frames("7", 10) == [7] and parse_frames("-1", 10) == [9]
    for bad in ("a:b", "1:2:3", "20:"):
        with pytest.raises(InputError):
            parse_frames(bad, 10)
    with pytest.raises(InputError, match="every"):
        parse_frames(":", 10, every=0)


@pytest.mark.parametrize("argv", [["render", "--help"], ["render", "overlay", "--help"], ["render", "scene", "--help"]])
def test_help(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "RESULT_DIR" in text or "overlay" in text
