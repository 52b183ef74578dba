"""Import intrinsics from other tools' calibration files into ``cameras.yaml``.

- EasyMocap ``intri.yml``: OpenCV FileStorage with a ``names`` list and, per camera,
  ``K_<name>`` (3x3) and ``dist_<name>`` (1x5) matrices (optionally ``H_<name>``/``W_<name>``).
- Pose2Sim / anipose ``Calib.toml``: one table per camera (``[cam_1]``) with ``name``,
  ``size`` [w, h], ``matrix`` 3x3, ``distortions`` [k1, k2, p1, p2], ``rotation`` (Rodrigues
  vector, world-to-camera), ``translation`` (in the calibration's own unit: metres for Pose2Sim)
  and ``fisheye``; tables without ``matrix`` (``[metadata]``) are skipped. Needs Python >= 3.11.
- Qualisys ``.qca.txt`` (XML; Pose2Sim's demo calibration): per ``cameras/camera`` (name =
  ``serial``), ``fov_video`` gives the image (``right - left + 1`` x ``bottom - top + 1``);
  ``intrinsic`` holds focal lengths and principal point in 1/64 pixel (``focalLengthU/V``,
  ``centerPointU/V``, the latter relative to the sensor, so ``fov_video``'s left/top is
  subtracted) and distortion read the way Pose2Sim reads it (``radialDistortion1/2``,
  ``tangentalDistortion1/2``, also divided by 64); ``transform`` holds the camera centre
  (``x, y, z``, mm, world Z up) and a rotation ``r11..r33`` whose matrix ``M`` (row-major)
  gives ``R_w2c = diag(1, -1, -1) @ M`` (Qualisys cameras look along their -z with y up).
- EasyMocap ``extri.yml`` (beside ``intri.yml``): ``Rot_<name>`` (3x3) or ``R_<name>`` (Rodrigues)
  and ``T_<name>``, world-to-camera.

:func:`read_calibration` reads any of them into :class:`CalibCamera` records (by file name).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from smartmocap.errors import InputError
from smartmocap.io.cameras_yaml import CameraSpec, SequenceConfig, read_cameras_yaml, validate_camera, write_cameras_yaml

_IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp"}


def _fs_matrix(fs: cv2.FileStorage, key: str) -> np.ndarray | None:
    node = fs.getNode(key)
    if node.empty() or node.isNone():
        return None
    mat = node.mat()
    return None if mat is None else np.asarray(mat, dtype=np.float64)


def _fs_int(fs: cv2.FileStorage, key: str) -> int | None:
    node = fs.getNode(key)
    if node.empty() or not (node.isInt() or node.isReal()):
        return None
    return int(node.real())


def read_easymocap_intri(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """EasyMocap ``intri.yml`` -> ``{name: (K (3,3) float64, dist (n,) float64)}`` in file order."""
    return {name: (K, dist) for name, (K, dist, _) in _read_intri(path).items()}


def _read_intri(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray, tuple[int, int] | None]]:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "calibration file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as e:
        raise InputError(path, f"not an OpenCV FileStorage file: {str(e).strip().splitlines()[-1]}") from None
    try:
        if not fs.isOpened():
            raise InputError(path, "not an OpenCV FileStorage file")
        names_node = fs.getNode("names")
        if names_node.empty() or not names_node.isSeq() or names_node.size() == 0:
            raise InputError(path, "missing the 'names' list of cameras")
        out = {}
        for i in range(names_node.size()):
            node = names_node.at(i)
            name = node.string() if node.isString() else str(int(node.real()))
            K = _fs_matrix(fs, f"K_{name}")
            if K is None or K.shape != (3, 3):
                raise InputError(path, f"camera {name!r}: missing or malformed K_{name} (3x3 matrix)")
            dist = _fs_matrix(fs, f"dist_{name}")
            dist = np.zeros(5) if dist is None else dist.reshape(-1)
            w, h = _fs_int(fs, f"W_{name}"), _fs_int(fs, f"H_{name}")
            out[name] = (K, dist, (w, h) if w and h else None)
        return out
    finally:
        fs.release()


def read_calib_toml(path: str | Path) -> dict[str, CameraSpec]:
    """Pose2Sim/anipose ``Calib.toml`` -> ``{name: CameraSpec}`` (static, with known extrinsics)."""
    path = Path(path)
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        raise InputError(path, "reading Calib.toml needs Python >= 3.11 (tomllib)") from None
    if not path.is_file():
        raise InputError(path, "calibration file not found")
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise InputError(path, f"invalid TOML: {e}") from None
    out: dict[str, CameraSpec] = {}
    for section, table in data.items():
        if not isinstance(table, dict) or "matrix" not in table:
            continue
        name = str(table.get("name", section))

        def fail(problem: str, name=name, section=section):
            raise InputError(path, f"camera {name!r} ([{section}]): {problem}")

        for key in ("size", "matrix"):
            if key not in table:
                fail(f"missing key {key!r}")
        if table.get("fisheye", False):
            fail("fisheye distortion is not supported")
        try:
            w, h = (float(v) for v in table["size"])
            rvec = np.asarray(table.get("rotation", [0.0, 0.0, 0.0]), dtype=np.float64).reshape(3)
            tvec = np.asarray(table.get("translation", [0.0, 0.0, 0.0]), dtype=np.float64).reshape(3)
            dist = np.asarray(table.get("distortions", [0.0] * 4), dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            fail("size must be [width, height], rotation and translation 3 numbers each")
        if w != int(w) or h != int(h):
            fail(f"size must be whole pixels, got {table['size']}")
        if not (np.isfinite(rvec).all() and np.isfinite(tvec).all()):
            fail("rotation or translation has NaN or infinite values")
        R = cv2.Rodrigues(rvec)[0]
        if name in out:
            fail("camera name used twice")
        spec = CameraSpec(name=name, image_size=(int(w), int(h)), K=table["matrix"], dist=dist,
                          moving=False, R_w2c=R, t_w2c=tvec)
        out[name] = validate_camera(spec, path)
    if not out:
        raise InputError(path, "no camera tables (with 'matrix') found")
    return out


def _image_size_from_folder(folder: Path) -> tuple[int, int] | None:
    if not folder.is_dir():
        return None
    for p in sorted(folder.iterdir()):
        if p.suffix.lower() in _IMAGE_SUFFIXES:
            img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            if img is not None:
                return int(img.shape[1]), int(img.shape[0])
    return None


def import_intrinsics(
    sequence_root: str | Path,
    source_path: str | Path,
    fps: float | None = None,
    image_sizes: dict[str, tuple[int, int]] | None = None,
    overwrite: bool = False,
) -> SequenceConfig:
    """Write ``<sequence_root>/cameras.yaml`` from ``intri.yml`` / ``Calib.toml`` (by suffix).

    A new file needs ``fps``. An existing one is updated only with ``overwrite=True``: imported
    cameras get the new K, dist (and image size when the source has one) and keep their
    ``moving`` flag; other cameras and fps are kept. Image sizes missing from the source come
    from ``image_sizes``, the existing entry, or the first image in ``images/<name>/``.
    Known extrinsics from a Calib.toml are kept. Returns the written config.
    """
    root = Path(sequence_root)
    source_path = Path(source_path)
    target = root / "cameras.yaml"
    if source_path.suffix.lower() == ".toml":
        imported = {n: (s.K, s.dist, s.image_size, s) for n, s in read_calib_toml(source_path).items()}
    else:
        imported = {n: (K, d, size, None) for n, (K, d, size) in _read_intri(source_path).items()}
    if target.exists():
        if not overwrite:
            raise InputError(target, "already exists; pass overwrite=True to update it")
        cfg = read_cameras_yaml(target)
        if fps is not None:
            cfg.fps = float(fps)
    else:
        if fps is None:
            raise InputError(target, "fps is required to create cameras.yaml")
        cfg = SequenceConfig(fps=float(fps), keypoint_format=None, cameras={})
    image_sizes = image_sizes or {}
    for name, (K, dist, size, spec) in imported.items():
        old = cfg.cameras.get(name)
        size = size or image_sizes.get(name) or (old.image_size if old else None) \
            or _image_size_from_folder(root / "images" / name)
        if size is None:
            raise InputError(source_path, f"camera {name!r}: no image size (give image_sizes, or put an image in images/{name}/)")
        new = spec or CameraSpec(name=name, image_size=size, K=K, dist=dist)
        new.image_size = tuple(size)
        if old is not None:
            new.moving = old.moving
            if spec is None:  # intri.yml has no extrinsics: keep the known ones
                new.R_w2c, new.t_w2c = old.R_w2c, old.t_w2c
            elif new.moving:  # a calibration's static pose does not describe a moving camera
                new.R_w2c = new.t_w2c = None
        cfg.cameras[name] = validate_camera(new, source_path)
    root.mkdir(parents=True, exist_ok=True)
    write_cameras_yaml(target, cfg)
    return cfg


@dataclass
class CalibCamera:
    """One camera of a calibration file, before it is matched to a sequence's camera."""

    name: str
    K: np.ndarray
    """(3, 3) intrinsics in pixels of an image of ``image_size``."""
    dist: np.ndarray
    """OpenCV distortion (4, 5 or 8 coefficients)."""
    image_size: tuple[int, int] | None
    """(width, height) the calibration is for; None where the file does not say."""
    R_w2c: np.ndarray | None = None
    t_w2c: np.ndarray | None = None
    """Known world-to-camera pose (metres for Pose2Sim and Qualisys files), None where absent."""


def _qca_float(path: Path, el: ET.Element, key: str, cam: str) -> float:
    v = el.get(key)
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise InputError(path, f"camera {cam!r}: <{el.tag}> needs a number {key}=, got {v!r}") from None
    if not np.isfinite(x):
        raise InputError(path, f"camera {cam!r}: <{el.tag}> {key} is not finite")
    return x


def read_qca(path: str | Path) -> dict[str, CalibCamera]:
    """Qualisys ``.qca.txt`` -> ``{serial: CalibCamera}`` in file order (with known extrinsics)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "calibration file not found")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise InputError(path, f"not a Qualisys .qca.txt (XML) file: {e}") from None
    cams = root.findall("cameras/camera")
    if not cams:
        raise InputError(path, "no <cameras><camera> elements (not a Qualisys calibration?)")
    out: dict[str, CalibCamera] = {}
    for i, cam in enumerate(cams):
        name = cam.get("serial") or f"cam{i + 1}"
        fov, intr, tr = cam.find("fov_video"), cam.find("intrinsic"), cam.find("transform")
        for tag, el in (("fov_video", fov), ("intrinsic", intr), ("transform", tr)):
            if el is None:
                raise InputError(path, f"camera {name!r}: missing <{tag}>")

        def f(el, key, name=name):
            return _qca_float(path, el, key, name)

        left, top = f(fov, "left"), f(fov, "top")
        w, h = int(round(f(fov, "right") - left + 1)), int(round(f(fov, "bottom") - top + 1))
        K = np.array([[f(intr, "focalLengthU") / 64.0, 0.0, f(intr, "centerPointU") / 64.0 - left],
                      [0.0, f(intr, "focalLengthV") / 64.0, f(intr, "centerPointV") / 64.0 - top],
                      [0.0, 0.0, 1.0]])
        dist = np.array([f(intr, k) / 64.0 for k in ("radialDistortion1", "radialDistortion2",
                                                      "tangentalDistortion1", "tangentalDistortion2")])
        M = np.array([[f(tr, f"r{a}{b}") for b in (1, 2, 3)] for a in (1, 2, 3)])
        if not np.allclose(M @ M.T, np.eye(3), atol=1e-4) or np.linalg.det(M) <= 0:
            raise InputError(path, f"camera {name!r}: <transform> r11..r33 is not a rotation")
        R = np.diag([1.0, -1.0, -1.0]) @ M
        center = np.array([f(tr, k) for k in ("x", "y", "z")]) / 1000.0
        if name in out:
            raise InputError(path, f"camera {name!r}: serial used twice")
        out[name] = CalibCamera(name, K, dist, (w, h), R, -R @ center)
    return out


def read_easymocap_extri(path: str | Path, names: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """EasyMocap ``extri.yml`` -> ``{name: (R_w2c (3,3), t_w2c (3,))}`` for ``names``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "extrinsics file not found (EasyMocap keeps them in extri.yml beside intri.yml)")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise InputError(path, "not an OpenCV FileStorage file")
        out = {}
        for name in names:
            R = _fs_matrix(fs, f"Rot_{name}")
            if R is None:
                r = _fs_matrix(fs, f"R_{name}")
                R = None if r is None or r.size != 3 else cv2.Rodrigues(r.reshape(3))[0]
            t = _fs_matrix(fs, f"T_{name}")
            if R is None or t is None or R.shape != (3, 3) or t.size != 3:
                raise InputError(path, f"camera {name!r}: needs Rot_{name} (3x3) or R_{name} (3x1) and T_{name} (3x1)")
            out[name] = (R, t.reshape(3))
        return out
    finally:
        fs.release()


def read_calibration(path: str | Path, extrinsics: bool = False) -> dict[str, CalibCamera]:
    """Any supported calibration file -> ``{name: CalibCamera}`` in file order.

    By name: ``*.toml`` (Pose2Sim/anipose), ``*.qca.txt`` / ``*.qca`` / ``*.xml`` (Qualisys),
    ``*.yml`` / ``*.yaml`` (EasyMocap ``intri.yml``; with ``extrinsics``, also ``extri.yml`` from
    the same folder). Without ``extrinsics`` the poses are dropped.
    """
    path = Path(path)
    name = path.name.lower()
    if not path.is_file():
        raise InputError(path, "calibration file not found")
    if name.endswith(".toml"):
        cams = {n: CalibCamera(n, s.K, s.dist, s.image_size, s.R_w2c, s.t_w2c) for n, s in read_calib_toml(path).items()}
    elif name.endswith((".qca.txt", ".qca", ".xml")):
        cams = read_qca(path)
    elif name.endswith((".yml", ".yaml")):
        cams = {n: CalibCamera(n, K, d, size) for n, (K, d, size) in _read_intri(path).items()}
        if extrinsics:
            for n, (R, t) in read_easymocap_extri(path.with_name("extri.yml"), list(cams)).items():
                cams[n].R_w2c, cams[n].t_w2c = R, t
    else:
        raise InputError(path, "unknown calibration format: expected Calib.toml (Pose2Sim/anipose), "
                               "*.qca.txt (Qualisys) or intri.yml (EasyMocap)")
    if not extrinsics:
        for c in cams.values():
            c.R_w2c = c.t_w2c = None
    return cams
