"""BVH export: the SMPL skeleton's animation, for Blender and other animation tools.

The file (written by :func:`smartmocap.data.bvh.write_bvh`, parsed back by
:func:`smartmocap.data.bvh.read_bvh`):

- **22 joints**, SMPL's body joints with SMPL's names (``pelvis`` ... ``right_wrist``), in
  depth-first order of SMPL's tree. ``pelvis`` is the ROOT with 6 channels
  ``Xposition Yposition Zposition Zrotation Xrotation Yrotation``, every other joint 3
  (``Zrotation Xrotation Yrotation``: ``R = Rz @ Rx @ Ry``, degrees).
- **Axes: Y up.** The result's Z-up world is written as ``x_bvh = (x, z, -y)``
  (:data:`~smartmocap.export.common.Z_UP_TO_Y_UP`), which Blender's importer (Forward -Z, Up Y,
  its defaults) turns back into the result's world exactly.
- **Rest pose:** SMPL's T-pose in SMPL's body frame, which already is Y up and faces +Z with
  the body's left on +X: every joint frame is parallel to the file's axes at zero rotation, as
  BVH tools expect. OFFSETs are the rest-joint differences ``J_j - J_parent`` of the result's
  betas (bone lengths are the body's). The root OFFSET is zero, so that readers that add it to
  the position channels and readers that replace it with them agree.
- **End Sites:** wrists end at SMPL's hand joints; the head at the top of the head, the toes at
  the tip of the foot (the farthest rest vertices skinned to them).
- **Motion:** the root position channels hold the pelvis joint (SMPL ``transl`` + rest pelvis),
  the root rotation ``Z_UP_TO_Y_UP @ R_global_orient``, the others SMPL's local rotations; each
  Euler channel is unwrapped over time (no 360-degree jumps). ``Frame Time`` is 1 / fps.
- **Units:** metres (``units="m"``, Blender's default import scale 1.0 gives the true size) or
  centimetres (``"cm"``, MotionBuilder's and many BVH tools' unit; import with scale 0.01).

Beside the BVH, :func:`write` puts ``<stem>.mapping.yaml``, the joint mapping with which
``smartmocap import-bvh FILE --mapping <stem>.mapping.yaml`` reads the file back onto the body.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import yaml

from smartmocap.body.skeleton import BODY_PARENTS, JOINT_INDEX, JOINT_NAMES, NUM_BODY_JOINTS
from smartmocap.data.bvh import Bvh, depth_first_order, motion_from_rotations, write_bvh
from smartmocap.export.common import Z_UP_TO_Y_UP, ExportConfig, ExportSource, write_atomic
from smartmocap.geometry import rotations as rot

UNITS_PER_M = {"m": 1.0, "cm": 100.0}
ROTATION_CHANNELS = ["Zrotation", "Xrotation", "Yrotation"]
ROOT_CHANNELS = ["Xposition", "Yposition", "Zposition", *ROTATION_CHANNELS]


def end_site_offsets(rest_joints: np.ndarray, rest_vertices: np.ndarray | None, weights: np.ndarray | None
                     ) -> dict[int, np.ndarray]:
    """End Site offsets (body frame, metres) of the leaf joints, keyed by SMPL joint id.

    Wrists: SMPL's hand joints. Head: up to the highest rest vertex skinned mostly to it. Toes:
    forward to the foremost rest vertex skinned mostly to it. Without a mesh, half the parent
    bone along the parent bone's direction.
    """
    J = rest_joints
    out: dict[int, np.ndarray] = {
        JOINT_INDEX["left_wrist"]: J[JOINT_INDEX["left_hand"]] - J[JOINT_INDEX["left_wrist"]],
        JOINT_INDEX["right_wrist"]: J[JOINT_INDEX["right_hand"]] - J[JOINT_INDEX["right_wrist"]],
    }
    owner = None if weights is None or rest_vertices is None else weights.argmax(1)
    for name, axis in (("head", 1), ("left_foot", 2), ("right_foot", 2)):
        j = JOINT_INDEX[name]
        off = np.zeros(3)
        if owner is not None and (owner == j).any():
            off[axis] = max(float(rest_vertices[owner == j, axis].max() - J[j, axis]), 0.0)
        if off[axis] < 1e-3:  # no mesh, or nothing beyond the joint
            off = 0.5 * (J[j] - J[BODY_PARENTS[j]])
        out[j] = off
    return out


def build_bvh(global_orient: np.ndarray, body_pose: np.ndarray, transl: np.ndarray, rest_joints: np.ndarray,
              fps: float, units: str = "m", end_sites: dict[int, np.ndarray] | None = None) -> Bvh:
    """The BVH of a motion: axis-angle ``global_orient (N, 3)``, ``body_pose (N, 63)``, ``transl (N, 3)``
    (world, metres), the shape's ``rest_joints (>=22, 3)`` (body frame) -> :class:`Bvh` (module docstring)."""
    s = UNITS_PER_M[units]
    order = depth_first_order(BODY_PARENTS)
    pos_in_file = {j: k for k, j in enumerate(order)}
    J = np.asarray(rest_joints, dtype=np.float64)
    n = global_orient.shape[0]
    aa = np.concatenate([global_orient, body_pose], 1).reshape(n, NUM_BODY_JOINTS, 3)
    R_local = rot.axis_angle_to_matrix(torch.as_tensor(aa, dtype=torch.float64))  # (N, 22, 3, 3)
    A = torch.as_tensor(Z_UP_TO_Y_UP)
    R_local[:, 0] = A @ R_local[:, 0]
    offsets = np.zeros((NUM_BODY_JOINTS, 3))
    for j in range(1, NUM_BODY_JOINTS):
        offsets[j] = (J[j] - J[BODY_PARENTS[j]]) * s
    root_pos = (np.asarray(transl, dtype=np.float64) + J[0]) @ Z_UP_TO_Y_UP.T * s
    channels = [list(ROOT_CHANNELS) if j == 0 else list(ROTATION_CHANNELS) for j in order]
    motion = motion_from_rotations(R_local[:, order], root_pos, channels, offsets[order])
    # unwrap every rotation channel over time: +-360 degrees gives the same rotation
    c = 0
    for ch in channels:
        for name in ch:
            if name.endswith("rotation"):
                motion[:, c] = np.rad2deg(np.unwrap(np.deg2rad(motion[:, c])))
            c += 1
    ends = {pos_in_file[j]: np.asarray(v, dtype=np.float64) * s for j, v in (end_sites or {}).items()}
    parents = [-1 if BODY_PARENTS[j] < 0 else pos_in_file[BODY_PARENTS[j]] for j in order]
    return Bvh([JOINT_NAMES[j] for j in order], parents, offsets[order], channels, 1.0 / fps, motion, ends)


def import_mapping(units: str = "m") -> dict:
    """The joint mapping (``smartmocap import-bvh --mapping``) of an exported file: every SMPL body
    joint is the BVH joint of its name; Y up; metres per file unit."""
    return {
        "name": "smartmocap-export",
        "up_axis": "Y",
        "units_to_m": 1.0 / UNITS_PER_M[units],
        "end_correction": "root",
        "joints": {name: name for name in JOINT_NAMES[:NUM_BODY_JOINTS]},
        "unmapped": [],
    }


def mapping_path(out: Path) -> Path:
    return out.with_name(out.stem + ".mapping.yaml")


def outputs(out: Path) -> list[Path]:
    """Files :func:`write` creates for ``out``."""
    return [out, mapping_path(out)]


def write(src: ExportSource, out: Path, cfg: ExportConfig, log: Callable[[str], None] | None = None) -> list[Path]:
    """Write ``out`` (the BVH) and its import mapping; returns the files written."""
    bm = src.body_model()
    rest = src.rest_joints()
    ends = end_site_offsets(rest, src.rest_vertices(), bm.weights.numpy())
    bvh = build_bvh(src.take("global_orient"), src.take("body_pose"), src.take("transl"), rest, src.fps, cfg.units, ends)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    try:
        write_bvh(tmp, bvh, precision=6)
        tmp.replace(out)
    finally:
        if tmp.exists():
            tmp.unlink()
    header = (f"# Joint mapping of {out.name} (written by smartmocap export):\n"
              f"#   smartmocap import-bvh {out.name} --mapping {mapping_path(out).name} --out DIR\n")
    write_atomic(mapping_path(out), header + yaml.safe_dump(import_mapping(cfg.units), sort_keys=False))
    return outputs(out)
