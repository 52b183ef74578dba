"""The numpy z-buffer rasterizer: exact pixel coverage, occlusion, perspective-correct depth, culling, shading."""

from __future__ import annotations

import numpy as np
import pytest

from smartmocap.render import raster


def _pixels(frag: raster.Fragments) -> set[tuple[int, int]]:
    ys, xs = np.nonzero(frag.full("mask"))
    return {(int(x), int(y)) for x, y in zip(xs, ys)}


def test_right_triangle_covers_exactly_the_pixel_centres_inside_or_on_it():
    # corners on pixel centres (integers): covered = {x >= 2, y >= 2, x + y <= 12}, edges included
    uv = np.array([[[2.0, 2.0], [10.0, 2.0], [2.0, 10.0]]])
    frag = raster.rasterize_screen(uv, np.ones((1, 3)), (16, 14))
    expected = {(x, y) for x in range(16) for y in range(14) if x >= 2 and y >= 2 and x + y <= 12}
    assert _pixels(frag) == expected
    assert len(expected) == 45
    # the region is the triangle's bounding box, and its depth is the plane's
    assert (frag.x0, frag.y0, frag.face.shape) == (2, 2, (9, 9))
    assert np.allclose(frag.depth[frag.mask], 1.0)
    b = frag.full("bary")[2, 10]  # pixel (x=10, y=2) is the second corner
    assert np.allclose(b, [0, 1, 0], atol=1e-6)
    # shifted by half a pixel: the legs fall between pixel centres, the hypotenuse x + y = 13 still on some
    uv2 = uv + 0.5
    assert _pixels(raster.rasterize_screen(uv2, np.ones((1, 3)), (16, 14))) == \
        {(x, y) for x in range(3, 11) for y in range(3, 11) if x + y <= 13}


def test_same_triangle_through_a_camera_and_back_face_culling():
    K = np.array([[10.0, 0, 0], [0, 10.0, 0], [0, 0, 1]])
    # (2,2), (2,10), (10,2) on screen: clockwise with y down -> a front face
    v = np.array([[0.4, 0.4, 2.0], [0.4, 2.0, 2.0], [2.0, 0.4, 2.0]])
    f = np.array([[0, 1, 2]])
    frag = raster.rasterize(v, f, K, (16, 14))
    assert _pixels(frag) == {(x, y) for x in range(16) for y in range(14) if x >= 2 and y >= 2 and x + y <= 12}
    assert np.allclose(frag.depth[frag.mask], 2.0)
    assert not raster.rasterize(v, f[:, ::-1], K, (16, 14)).mask.any()  # reversed: a back face, culled
    assert raster.rasterize(v, f[:, ::-1], K, (16, 14), cull_back=False).mask.sum() == 45
    behind = v * np.array([1, 1, -1])
    assert not raster.rasterize(behind, f, K, (16, 14), cull_back=False).mask.any()


@pytest.mark.parametrize("near_first", [True, False])
def test_the_nearer_triangle_wins_whatever_the_order(near_first):
    big_far = np.array([[[0.0, 0.0], [30.0, 0.0], [0.0, 30.0]]])
    small_near = np.array([[[5.0, 5.0], [15.0, 5.0], [5.0, 15.0]]])
    uv = np.concatenate([small_near, big_far] if near_first else [big_far, small_near])
    z = np.array([[2.0] * 3, [4.0] * 3] if near_first else [[4.0] * 3, [2.0] * 3])
    near_id = 0 if near_first else 1
    frag = raster.rasterize_screen(uv, z, (32, 32))
    face, depth = frag.full("face"), frag.full("depth")
    assert face[8, 8] == near_id and depth[8, 8] == pytest.approx(2.0)
    assert face[20, 3] == 1 - near_id and depth[20, 3] == pytest.approx(4.0)
    assert face[31, 31] == -1 and np.isinf(depth[31, 31])
    inside_near = {(x, y) for x in range(5, 16) for y in range(5, 16) if x + y <= 20}
    assert {p for p in _pixels(frag) if face[p[1], p[0]] == near_id} == inside_near


def test_interpenetrating_triangles_split_per_pixel():
    # one screen triangle twice: flat at z = 3, and tilted from z = 2 to z = 4 towards its corner (40, 0);
    # 1/z of the tilted one is 1/2 - b2/4, so it is nearer where b2 = x / 40 < 2/3
    uv = np.array([[[0.0, 0.0], [0.0, 40.0], [40.0, 0.0]]] * 2)
    z = np.array([[3.0, 3.0, 3.0], [2.0, 2.0, 4.0]])
    face = raster.rasterize_screen(uv, z, (41, 41)).full("face")
    ys, xs = np.nonzero(face >= 0)
    assert (face[ys, xs] == np.where(xs < 80 / 3, 1, 0)).all()


def test_depth_is_perspective_correct():
    # a plane tilted in depth: each pixel's depth must be where its ray meets the plane
    K = np.array([[50.0, 0, 32], [0, 50.0, 32], [0, 0, 1]])
    v = np.array([[-1.0, -1.0, 2.0], [-1.0, 1.0, 2.0], [1.0, -1.0, 6.0]])
    frag = raster.rasterize(v, np.array([[0, 1, 2]]), K, (64, 64), cull_back=False)
    n = np.cross(v[1] - v[0], v[2] - v[0])
    ys, xs = np.nonzero(frag.full("mask"))
    rays = np.stack([(xs - 32) / 50.0, (ys - 32) / 50.0, np.ones(len(xs))], -1)
    z_true = (n @ v[0]) / (rays @ n)
    assert len(xs) > 200
    assert np.allclose(frag.full("depth")[ys, xs], z_true, rtol=1e-5)
    # and the barycentrics are those of the 3D point
    b = frag.full("bary")[ys, xs].astype(np.float64)
    assert np.allclose(b @ v, rays * z_true[:, None], atol=1e-4)


def test_chunking_gives_the_same_picture():
    rng = np.random.default_rng(0)
    uv = rng.uniform(-10, 90, size=(60, 3, 2))
    z = rng.uniform(1, 5, size=(60, 3))
    a = raster.rasterize_screen(uv, z, (80, 70))
    b = raster.rasterize_screen(uv, z, (80, 70), chunk=37)  # large triangles cut into bands of rows
    assert np.array_equal(a.full("face"), b.full("face"))
    assert np.allclose(a.full("depth"), b.full("depth"))


def test_headlight_shading_and_compositing():
    K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    h = 0.5
    v = np.array([[-h, -h, 2.0], [h, -h, 2.0], [h, h, 2.0], [-h, h, 2.0]])
    f = np.array([[0, 2, 1], [0, 3, 2]])  # facing the camera
    frag, rgb = raster.render_mesh_rgba(v, f, K, (100, 100), colors=(1.0, 0.5, 0.0), ambient=0.2)
    full = np.zeros((100, 100, 3), np.float32)
    full[frag.region] = rgb
    # Gouraud: |n . d| at every corner is z / |corner| (all equal here), interpolated
    lit = 0.2 + 0.8 * 2.0 / np.linalg.norm(v[0])
    assert np.allclose(full[frag.full("mask")], [lit, lit / 2, 0.0], atol=1e-5)
    # flat: one value per face, from its centroid
    _, flat = raster.render_mesh_rgba(v, f, K, (100, 100), colors=(1.0, 1.0, 1.0), smooth=False, ambient=0.2)
    cen = v[f[0]].mean(0)
    assert flat[frag.mask][:, 0].max() == pytest.approx(0.2 + 0.8 * 2.0 / np.linalg.norm(cen), abs=1e-5)
    # turned by 60 degrees about y: darker
    c, s_ = np.cos(np.radians(60)), np.sin(np.radians(60))
    Ry = np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]])
    tilted = (v - [0, 0, 2.0]) @ Ry.T + [0, 0, 2.0]
    fr2, rgb2 = raster.render_mesh_rgba(tilted, f, K, (100, 100), colors=(1.0, 0.5, 0.0), ambient=0.2, cull_back=False)
    assert rgb2[fr2.mask][:, 0].max() < 0.2 + 0.8 * 0.6
    # compositing at half opacity; nothing outside the mesh
    img = raster.composite(np.zeros((100, 100, 3), np.uint8), frag, rgb, opacity=0.5)
    assert tuple(img[50, 50]) == (round(127.5 * lit), round(63.75 * lit), 0) and tuple(img[5, 5]) == (0, 0, 0)
    assert raster.vertex_normals(v, f)[0] == pytest.approx([0, 0, -1])


def test_nothing_to_draw():
    frag = raster.rasterize_screen(np.zeros((0, 3, 2)), np.zeros((0, 3)), (10, 8))
    assert frag.full("mask").shape == (8, 10) and not frag.full("mask").any()
    off = np.array([[[20.0, 20.0], [30.0, 20.0], [20.0, 30.0]]])
    assert not raster.rasterize_screen(off, np.ones((1, 3)), (10, 8)).full("mask").any()
