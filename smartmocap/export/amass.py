"""AMASS-layout export: the motion as an ``.npz`` that AMASS readers, HuMoR-style code and this
project's own readers (:func:`smartmocap.data.amass.read_amass`, the prior's training windows)
load.

No conversion is needed: AMASS's world is Z up like the result's, AMASS ``trans`` is SMPL's
translation (the pelvis is ``trans + J_rest_pelvis(betas)``, section 1.3 of docs/FORMATS.md),
and ``root_orient`` maps the body frame to that world, as the result's ``global_orient`` does.

Keys:

- ``poses``: ``(N, 156)`` float32 in AMASS's SMPL+H layout (root orientation 0:3, 21 body
  joints 3:66, 30 hand joints 66:156, all zero), or ``(N, 72)`` with ``layout="smpl"`` (two
  SMPL hand joints 66:72, zero);
- ``trans (N, 3)``, ``root_orient (N, 3)``, ``pose_body (N, 63)``, and for SMPL+H
  ``pose_hand (N, 90)`` zeros and ``dmpls (N, 8)`` zeros (AMASS's soft-tissue coefficients);
- ``betas``: the result's 10, zero-padded to 16 for SMPL+H (AMASS's count);
- ``gender`` ``'neutral'``, ``mocap_framerate`` (and ``mocap_frame_rate``, the newer AMASS
  spelling), float64;
- ``surface_model_type``: ``'smplh'`` or ``'smpl'`` (the layout); ``body_model``: the kind of
  body model the betas belong to (``standin``, ``smpl``, ``smplh``), as processed clips store it;
- ``contacts (N, 4)`` bool: foot contacts of left ankle, left toe, right ankle, right toe: the
  fit's own labels (the result's ``contacts``, from the ground the fit levelled its world on),
  else HuMoR's rule on the joints (:func:`smartmocap.data.amass.foot_contacts`, floor at z = 0);
- ``frame_ids (N,)``: the result's frame ids of the exported frames.
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from smartmocap.data.amass import foot_contacts, sole_offset
from smartmocap.export.common import ExportConfig, ExportSource, write_atomic

AMASS_NUM_BETAS = {"smplh": 16, "smpl": 10}
POSE_WIDTH = {"smplh": 156, "smpl": 72}


def amass_arrays(src: ExportSource, layout: str = "smplh") -> dict[str, np.ndarray]:
    """The ``.npz`` arrays of the exported frames (module docstring)."""
    n = src.num_frames
    go, bp, tr = src.take("global_orient"), src.take("body_pose"), src.take("transl")
    poses = np.zeros((n, POSE_WIDTH[layout]))
    poses[:, :3] = go
    poses[:, 3:66] = bp
    betas = np.zeros(max(AMASS_NUM_BETAS[layout], src.betas.size))
    betas[: src.betas.size] = src.betas
    bm = src.body_model()
    sole = sole_offset(bm, torch.as_tensor(src.betas))
    contacts = src.take("contacts") if "contacts" in src.result else foot_contacts(src.take("joints"), src.fps, sole)
    out = {
        "poses": poses.astype(np.float32),
        "trans": tr.astype(np.float32),
        "root_orient": go.astype(np.float32),
        "pose_body": bp.astype(np.float32),
        "betas": betas.astype(np.float32),
        "gender": np.array("neutral"),
        "mocap_framerate": np.array(src.fps, dtype=np.float64),
        "mocap_frame_rate": np.array(src.fps, dtype=np.float64),
        "surface_model_type": np.array(layout),
        "body_model": np.array(str(getattr(bm, "kind", src.body_model_spec))),
        "contacts": contacts.astype(bool),
        "frame_ids": src.frame_ids.astype(np.int64),
    }
    if layout == "smplh":
        out["pose_hand"] = np.zeros((n, 90), dtype=np.float32)
        out["dmpls"] = np.zeros((n, 8), dtype=np.float32)
    return out


def outputs(out: Path) -> list[Path]:
    return [out]


def write(src: ExportSource, out: Path, cfg: ExportConfig, log: Callable[[str], None] | None = None) -> list[Path]:
    """Write the AMASS-layout ``out`` (.npz, whole or not at all)."""
    arrays = amass_arrays(src, cfg.amass_layout)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_atomic(out, buf.getvalue())
    if log is not None and abs(src.fps - 30.0) > 1e-6:
        log(f"note: {out} is at {src.fps:g} fps; the motion prior's training windows expect 30 fps clips "
            "(smartmocap import-amass resamples)")
    return [out]
