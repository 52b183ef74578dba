"""Stage 1 of ``smartmocap fit``: which initializer places the body and cameras, and its State.

The per-view estimates (keypoint regressor, or PARE where ``regressor/<camera>/`` holds it) of
the fitted cameras and frames go to one of ``fitting/init.py``'s initializers:

- ``known_cameras``: the calibrated cameras of cameras.yaml (:func:`init_with_cameras`);
- multi-view geometry (``init.method: mvg``, or ``auto`` with two or more static cameras that see
  the person): the static cameras' relative poses from the keypoints (``fitting/mvg.py``), used
  (:func:`init_from_mvg`) unless it could not place every camera, its structure is thinner than
  ``init.mvg_min_spread_m`` (``auto``) or it disagrees with the views (with fewer than
  ``init.mvg_trust_static`` static cameras, ``auto``): then the views place all;
- else the views alone (:func:`init_from_views`).

:func:`held_static_cameras` says in which later stages static cameras from the geometry stay held.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from smartmocap.errors import InputError
from smartmocap.fitting.config import FitConfig
from smartmocap.fitting.data import FitData
from smartmocap.fitting.init import SequenceInit, init_from_mvg, init_from_views, init_with_cameras, mvg_agrees_with_views
from smartmocap.fitting.mvg import relative_cameras, structure_spread
from smartmocap.fitting.state import State
from smartmocap.regressor.estimates import ViewEstimate
from smartmocap.regressor.infer import regress_sequence
from smartmocap.regressor.model import load_regressor

HOLD_STAGES = ("chunks", "stitched", "final")
"""The stages ``init.mvg_hold`` can apply to (``init.mvg_hold_stages``)."""


def initialize(cfg: FitConfig, seq, data: FitData, body_model, pose_prior, motion_prior) -> tuple[State, dict]:
    """Stage 1 for the cameras and frames of ``data`` -> a one-problem :class:`State` and its info."""
    model = load_regressor(cfg.init.weights) if cfg.init.weights else None
    views_all, rinfo = regress_sequence(seq, model=model, use_pare=cfg.init.use_pare, body_model=body_model)
    views = _select_views(views_all, seq, data)
    moving = data.moving.cpu().numpy()
    extra: dict = {}
    static_seen = int((~moving & data.visible_cameras().cpu().numpy()).sum())
    use_mvg = cfg.init.method == "mvg" or (cfg.init.method == "auto" and static_seen >= 2)
    if cfg.known_cameras:
        R, t = known_extrinsics(seq, data)
        init = init_with_cameras(views, R, t, body_model, pose_prior)
        method = "known cameras"
    elif use_mvg:
        init, method, extra = _init_mvg(cfg, data, views, moving, static_seen, body_model, pose_prior, motion_prior)
    else:
        init = init_from_views(views, moving, body_model, pose_prior, motion_prior, data.fps)
        method = "regressor"
    info = {"method": method, "views": {n: rinfo.views[n] for n in data.camera_names}, **init.info, **extra}
    return _state_of(init, pose_prior, data.num_frames), info


def _select_views(views_all: list[ViewEstimate], seq, data: FitData) -> list[ViewEstimate]:
    """The estimates of ``data``'s cameras (of the sequence's), cut to ``data``'s frames."""
    names = list(seq.camera_names)
    sel = [names.index(n) for n in data.camera_names]
    fidx = np.searchsorted(seq.frame_ids, data.frame_ids.cpu().numpy())
    views = []
    for c in sel:
        v = views_all[c]
        views.append(type(v)(global_orient_c=v.global_orient_c[fidx], transl_c=v.transl_c[fidx],
                             body_pose=v.body_pose[fidx], betas=v.betas, up_c=v.up_c[fidx], conf=v.conf[fidx],
                             source=v.source))
    return views


def _init_mvg(cfg: FitConfig, data: FitData, views: list[ViewEstimate], moving: np.ndarray, static_seen: int,
              body_model, pose_prior, motion_prior) -> tuple[SequenceInit, str, dict]:
    """Multi-view geometry, or the views where it fails (module docstring) -> ``(init, method, info)``."""
    if static_seen < 2:
        raise InputError(cfg.sequence, f"init.method mvg needs two or more static cameras that see the person "
                         f"({static_seen} do)")
    kp = torch.cat([data.kp2d, data.conf[..., None]], -1).cpu().numpy()
    mv = relative_cameras(kp, data.K.cpu().numpy(), data.dist.cpu().numpy(), moving,
                          rng=np.random.default_rng(cfg.seed), keypoint_format=data.keypoint_format,
                          options=cfg.init.mvg)
    extra = {"mvg_reprojection_px": [float(x) for x in mv.reprojection_px], "mvg_ok": mv.ok.tolist(),
             "mvg_scale": str(mv.info.get("scale"))}
    agrees, angle = mvg_agrees_with_views(views, mv.R_w2c, moving) if mv.ok.all() else (False, float("nan"))
    extra["mvg_views_disagreement_deg"] = angle
    trusted = static_seen >= cfg.init.mvg_trust_static
    extra["mvg_trusted_without_views_check"] = bool(trusted)
    metric = (mv.info.get("scale") or {}).get("mode") == "body"  # points in metres
    spread = structure_spread(mv.points_w) if metric else np.full(3, np.nan)
    extra["mvg_structure_std_m"] = [float(x) for x in spread] if metric else None
    thin = (cfg.init.method == "auto" and cfg.init.mvg_min_spread_m > 0 and metric
            and not spread[1] >= cfg.init.mvg_min_spread_m)
    if mv.ok.all() and not thin and (agrees or trusted or cfg.init.method == "mvg"):
        return init_from_mvg(views, mv.R_w2c, mv.t_w2c, moving, body_model, pose_prior, data.fps), "mvg", extra
    # geometry could not place every camera, contradicts the views or is too thin: the regressor places all
    init = init_from_views(views, moving, body_model, pose_prior, motion_prior, data.fps)
    method = ("regressor (mvg could not place every camera)" if not mv.ok.all()
              else f"regressor (mvg structure spreads {spread[1]:.2f} m < init.mvg_min_spread_m)" if thin
              else f"regressor (mvg disagrees with the views by {angle:.0f} deg)")
    return init, method, extra


def _state_of(init: SequenceInit, pose_prior, num_frames: int) -> State:
    """The float32 one-problem :class:`State` of an initialization (body pose decoded from its latent)."""
    f = torch.float32
    go = torch.as_tensor(init.global_orient, dtype=f)[None]
    z = torch.as_tensor(init.pose_z, dtype=f)[None]
    with torch.no_grad():
        bp = pose_prior.decode_matrot(z)
    return State(global_orient=go, body_pose=bp, pose_z=z, transl=torch.as_tensor(init.transl, dtype=f)[None],
                 betas=torch.as_tensor(init.betas, dtype=f)[None], R_w2c=torch.as_tensor(init.R_w2c, dtype=f)[None],
                 t_w2c=torch.as_tensor(init.t_w2c, dtype=f)[None], starts=[0], lengths=[num_frames])


def known_extrinsics(seq, data: FitData) -> tuple[np.ndarray, np.ndarray]:
    """``(C, T, 3, 3)``, ``(C, T, 3)`` from cameras.yaml's extrinsics; InputError where one is missing."""
    C, T = data.num_cameras, data.num_frames
    R = np.zeros((C, T, 3, 3))
    t = np.zeros((C, T, 3))
    fidx = np.searchsorted(seq.frame_ids, data.frame_ids.cpu().numpy())
    for c, name in enumerate(data.camera_names):
        spec = seq.cameras[name]
        if spec.R_w2c is None or spec.t_w2c is None:
            raise InputError(Path(seq.root) / "cameras.yaml", f"camera {name} has no extrinsics (R_w2c, t_w2c); "
                             "--known-cameras needs them for every camera")
        Rc, tc = np.asarray(spec.R_w2c, dtype=np.float64), np.asarray(spec.t_w2c, dtype=np.float64)
        R[c] = Rc[fidx] if Rc.ndim == 3 else Rc
        t[c] = tc[fidx] if tc.ndim == 2 else tc
    return R, t


def held_static_cameras(cfg: FitConfig, method: str | None) -> dict[str, str]:
    """Per stage (``chunks``, ``stitched``, ``final``) what of the static cameras stays fixed:
    ``init.mvg_hold`` where multi-view geometry placed them (``method == "mvg"``) and the stage is
    in ``init.mvg_hold_stages``, else ``none``."""
    mvg = method == "mvg"
    return {st: cfg.init.mvg_hold if mvg and st in cfg.init.mvg_hold_stages else "none" for st in HOLD_STAGES}
