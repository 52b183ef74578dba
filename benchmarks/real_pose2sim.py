"""A real capture end to end: Pose2Sim's Demo_SinglePerson through `detect` and `fit` (not a test).

Downloads are not possible at run time; get the demo first:

    pip download --no-deps pose2sim==0.10.49 -d /tmp/p2s && cd /tmp/p2s && unzip -q pose2sim-0.10.49-py3-none-any.whl
    python benchmarks/real_pose2sim.py /tmp/p2s/Pose2Sim/Demo_SinglePerson --work runs/real_pose2sim \
        [--detector-python ~/.smartmocap-mediapipe/bin/python] [--detect-only]

Steps: (1) detect MediaPipe BlazePose keypoints in the four 60 fps videos with the Qualisys
calibration's intrinsics only (`Calib.qca.txt`); (2) triangulate every keypoint through the
calibrated cameras (undistorted DLT over the views with confidence >= --min-conf) and report the
reprojection residuals; (3) fit with `default_fit_config` (cameras unknown); (4) compare: a
similarity (scale, rotation, translation) aligns the fit's world to the calibration's, taken
from the fitted vs triangulated body points; after it, MCPE (camera centres, cm), MCOE (camera
rotations, rad) and the joints' distance to the triangulation (cm); the alignment's scale is
the fit's metric scale error. The camera-centres-only alignment is reported too. Targets
(issue 12): MCOE < 0.1 rad, MCPE < 30 cm, joints within 8 cm. Writes <work>/report.json (with the
wall times of detect and fit) and the fitted mesh over the videos' frame --overlay-frame
(<work>/overlay/<camera>/*.png, the four side by side in <work>/overlay.jpg).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

JOINT_POINTS = ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
                "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")


def triangulate(kp2d: np.ndarray, cams: list, min_conf: float) -> tuple[np.ndarray, np.ndarray]:
    """``kp2d (C, T, K, 3)`` and calibrated cameras -> ``(points (T, K, 3) NaN where < 2 views, residual px (C, T, K))``."""
    C, T, K, _ = kp2d.shape
    P, und = [], []
    for c, cam in enumerate(cams):
        P.append(np.hstack([cam.R_w2c, cam.t_w2c[:, None]]))
        xy = cv2.undistortPoints(kp2d[c, ..., :2].reshape(-1, 1, 2).astype(np.float64), np.asarray(cam.K),
                                 np.asarray(cam.dist)).reshape(T, K, 2)
        und.append(xy)
    X = np.full((T, K, 3), np.nan)
    for t in range(T):
        for k in range(K):
            rows = []
            for c in range(C):
                if kp2d[c, t, k, 2] >= min_conf:
                    x, y = und[c][t, k]
                    w = kp2d[c, t, k, 2]
                    rows += [w * (x * P[c][2] - P[c][0]), w * (y * P[c][2] - P[c][1])]
            if len(rows) >= 4:
                _, _, vt = np.linalg.svd(np.asarray(rows))
                X[t, k] = vt[-1, :3] / vt[-1, 3]
    res = np.stack([reprojection_residual(X, kp2d[c], cam, min_conf) for c, cam in enumerate(cams)])
    return X, res


def reprojection_residual(X: np.ndarray, kp2d: np.ndarray, cam, min_conf: float) -> np.ndarray:
    """Pixels from one camera's detections ``kp2d (T, K, 3)`` to the projection of ``X (T, K, 3)``
    (NaN where either is missing or the detection's confidence is below ``min_conf``)."""
    T, K = X.shape[:2]
    ok = np.isfinite(X).all(-1)
    pts = np.where(ok[..., None], X, 0.0).reshape(-1, 3)
    uv = cv2.projectPoints(pts, cv2.Rodrigues(np.asarray(cam.R_w2c))[0], np.asarray(cam.t_w2c),
                           np.asarray(cam.K), np.asarray(cam.dist))[0].reshape(T, K, 2)
    seen = ok & (kp2d[..., 2] >= min_conf)
    out = np.full((T, K), np.nan)
    out[seen] = np.linalg.norm(uv - kp2d[..., :2], axis=-1)[seen]
    return out


def noise_statistics(kp2d: np.ndarray, res: np.ndarray, names: tuple[str, ...], min_conf: float) -> dict:
    """What ``synth/noise.py``'s ``real`` model is fitted to: the residuals ``res (C, T, K)`` of the
    detections ``kp2d (C, T, K, 3)`` against their calibrated triangulation, in body heights
    (the vertical extent of the confident points per camera and frame): the median over every
    point (``REAL_SIGMA_REL`` = that median / sqrt(2 ln 2), the per-axis std of a 2D Gaussian with
    that median), and per body part of ``REAL_GROSS`` the share above 4x that median and the mean
    of those (gross errors). A triangulation through every view also absorbs part of each view's
    error (it underestimates the noise) and spreads one view's gross error over the others (it
    overestimates their rate): ``leave_one_out`` gives the same figures with each view's residual
    against the triangulation of the other views only, which errs the other way."""
    from smartmocap.synth.noise import REAL_GROSS, body_height_px

    H = body_height_px(kp2d[..., :2], kp2d[..., 2] >= min_conf)
    rel = res / np.where(H > 0, H, np.nan)[..., None]
    med = float(np.nanmedian(rel))
    parts = {}
    for part in REAL_GROSS:
        ks = [k for k, n in enumerate(names) if part in n and not (part == "index" and "foot" in n)]
        r = rel[..., ks]
        r = r[np.isfinite(r)]
        if r.size:
            g = r > 4 * med
            parts[part] = {"points": int(r.size), "gross_rate": round(float(g.mean()), 3),
                           "gross_mean_heights": round(float(r[g].mean()), 3) if g.any() else None,
                           "model": list(REAL_GROSS[part])}
    return {"median_residual_body_heights": round(med, 4), "body_height_px_median": float(np.nanmedian(H[H > 0])),
            "gross_threshold_body_heights": round(4 * med, 4), "parts": parts}


def similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama: ``dst ~ s R src + t`` for ``(N, 3)`` point sets -> ``(s, R, t)``."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (a ** 2).sum(1).mean())
    return s, R, md - s * R @ ms


def camera_errors(centers_fit, R_fit, centers_true, R_true, s, R, t) -> dict:
    c = (s * (R @ centers_fit.T)).T + t
    R_al = R_fit @ R.T  # world-to-camera in the calibration's world
    ang = [float(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1))) for a, b in zip(R_al, R_true)]
    mcpe = np.linalg.norm(c - centers_true, axis=-1) * 100
    return {"scale": s, "MCPE_cm": float(mcpe.mean()), "MCPE_cm_per_camera": mcpe.round(1).tolist(),
            "MCOE_rad": float(np.mean(ang)), "MCOE_rad_per_camera": np.round(ang, 4).tolist()}


def overlay_pictures(fit_dir: Path, work: Path, frame: int, cameras: list[str]) -> Path:
    """``smartmocap render overlay`` of one frame per camera into ``work/overlay/``, and the four
    side by side (each 480 px high) in ``work/overlay.jpg``."""
    from smartmocap.cli.main import main as cli

    out = work / "overlay"
    if cli(["render", "overlay", str(fit_dir), "--frames", str(frame), "--out", str(out), "--no-video", "--overwrite",
            "--no-progress"]) != 0:
        raise RuntimeError("render overlay failed")
    tiles = []
    for cam in cameras:
        (png,) = sorted((out / cam).glob("*.png"))
        img = cv2.imread(str(png))
        tiles.append(cv2.resize(img, (round(img.shape[1] * 480 / img.shape[0]), 480), interpolation=cv2.INTER_AREA))
    path = work / "overlay.jpg"
    cv2.imwrite(str(path), np.hstack(tiles), [cv2.IMWRITE_JPEG_QUALITY, 85])
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("demo", type=Path, help="path to Pose2Sim's Demo_SinglePerson")
    ap.add_argument("--work", type=Path, default=Path("runs/real_pose2sim"))
    ap.add_argument("--detector-python", default=None, help="Python of an environment with mediapipe==0.10.21")
    ap.add_argument("--detect-only", action="store_true", help="stop after detection and triangulation")
    ap.add_argument("--reuse-detections", action="store_true",
                    help="keep <work>/seq from an earlier run (its detect_report.json) instead of detecting again")
    ap.add_argument("--min-conf", type=float, default=0.5, help="views used for the triangulation")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="fit config override KEY=VALUE")
    ap.add_argument("--overlay-frame", type=int, default=50,
                    help="frame of the overlay pictures (<work>/overlay/, and all four side by side in <work>/overlay.jpg)")
    a = ap.parse_args(argv)

    from smartmocap.detect.run import DetectConfig, detect_sequence
    from smartmocap.io.calib_import import read_qca
    from smartmocap.io.sequence import load_sequence

    calib = a.demo / "calibration" / "Calib.qca.txt"
    seq_dir = a.work / "seq"
    report: dict = {}
    t0 = time.perf_counter()
    if a.reuse_detections and (seq_dir / "detect_report.json").is_file():
        det = json.loads((seq_dir / "detect_report.json").read_text())
        report["detect"] = {"reused": str(seq_dir), **det}
    else:
        det = detect_sequence(DetectConfig(input=a.demo / "videos", out=seq_dir, calib=calib, overwrite=True,
                                           images=True, detector_python=a.detector_python), progress=True)
        report["detect"] = {"wall_s": round(time.perf_counter() - t0, 2), **det}
    seq = load_sequence(seq_dir)
    truth = read_qca(calib)
    cams = [truth[n] for n in seq.camera_names]
    X, res = triangulate(seq.kp2d_obs, cams, a.min_conf)
    names = seq.keypoint_format.names
    per_kp = {n: float(np.nanmedian(res[..., k])) for k, n in enumerate(names) if np.isfinite(res[..., k]).any()}
    report["triangulation"] = {"min_conf": a.min_conf, "residual_px_median": float(np.nanmedian(res)),
                               "residual_px_p90": float(np.nanpercentile(res, 90)),
                               "points_triangulated": float(np.isfinite(X).all(-1).mean()),
                               "residual_px_median_per_keypoint": {k: round(v, 2) for k, v in per_kp.items()}}
    report["noise_statistics"] = noise_statistics(seq.kp2d_obs, res, names, a.min_conf)
    loo = np.full_like(res, np.nan)
    for c in range(len(cams)):  # each view against the triangulation of the others
        others = seq.kp2d_obs.copy()
        others[c, ..., 2] = 0.0
        Xo, _ = triangulate(others, cams, a.min_conf)
        loo[c] = reprojection_residual(Xo, seq.kp2d_obs[c], cams[c], a.min_conf)
    report["noise_statistics"]["leave_one_out"] = noise_statistics(seq.kp2d_obs, loo, names, a.min_conf)
    for n in seq.camera_names:
        d = det["cameras"][n]
        print(f"{n}: {d['frames_with_subject']}/{d['frames']} frames with the subject, {d['frames_per_second']:.1f} frames/s")
    print(f"triangulation residual: median {report['triangulation']['residual_px_median']:.1f} px, "
          f"p90 {report['triangulation']['residual_px_p90']:.1f} px")
    a.work.mkdir(parents=True, exist_ok=True)
    if a.detect_only:
        (a.work / "report.json").write_text(json.dumps(report, indent=2))
        print(f"wrote {a.work / 'report.json'}")
        return 0

    from smartmocap import config
    from smartmocap.fitting.config import DEFAULT_CONFIG_FILE, FitConfig
    from smartmocap.fitting.fit import fit
    from smartmocap.io.results import load_result

    cfg = config.load(FitConfig, DEFAULT_CONFIG_FILE, overrides={"sequence": str(seq_dir), "out": str(a.work / "fit")},
                      sets=a.sets)  # --set values read as YAML, like the CLI's
    t1 = time.perf_counter()
    out = fit(cfg)
    report["fit_wall_s"] = round(time.perf_counter() - t1, 1)
    r = load_result(Path(out) / "result.npz")
    index = {int(f): t for t, f in enumerate(seq.frame_ids)}
    rows = [index.get(int(f)) for f in r["frame_ids"]]
    keep = [i for i, t in enumerate(rows) if t is not None]
    kp3d = np.asarray(r["keypoints3d"])[keep]
    tri = X[[rows[i] for i in keep]]
    jk = [names.index(n) for n in JOINT_POINTS]
    ok = np.isfinite(kp3d[:, jk]).all(-1) & np.isfinite(tri[:, jk]).all(-1)
    src, dst = kp3d[:, jk][ok], tri[:, jk][ok]
    s, R, t = similarity(src, dst)
    err = np.linalg.norm((s * (R @ src.T)).T + t - dst, axis=-1) * 100
    R_fit = np.asarray(r["R_w2c"])[:, 0]
    c_fit = np.einsum("cji,cj->ci", R_fit, -np.asarray(r["t_w2c"])[:, 0])
    c_true = np.stack([-c.R_w2c.T @ c.t_w2c for c in cams])
    R_true = np.stack([c.R_w2c for c in cams])
    report["cameras_aligned_by_joints"] = camera_errors(c_fit, R_fit, c_true, R_true, s, R, t)
    report["cameras_aligned_by_centres"] = camera_errors(c_fit, R_fit, c_true, R_true, *similarity(c_fit, c_true))
    report["joints_vs_triangulation_cm"] = {"mean": float(err.mean()), "median": float(np.median(err)),
                                            "p90": float(np.percentile(err, 90)), "scale": s}
    report["targets"] = {"MCOE_rad < 0.1": report["cameras_aligned_by_joints"]["MCOE_rad"] < 0.1,
                         "MCPE_cm < 30": report["cameras_aligned_by_joints"]["MCPE_cm"] < 30,
                         "joints_cm < 8": report["joints_vs_triangulation_cm"]["mean"] < 8}
    # per keypoint: the fit's reprojection residual against the detections' own calibrated triangulation
    pred, obs = np.asarray(r["kp2d_pred"], np.float64), np.asarray(r["kp2d_obs"], np.float64)
    fit_res = np.linalg.norm(pred - obs[..., :2], axis=-1)
    fit_res[~(obs[..., 2] >= a.min_conf) | ~np.isfinite(fit_res)] = np.nan
    tri_res = res[:, [rows[i] for i in keep]]
    ratios = {}
    for k, n in enumerate(names):
        f, t_ = fit_res[:, keep, k], tri_res[..., k]
        if np.isfinite(f).any() and np.isfinite(t_).any():
            ratios[n] = {"fit_px": round(float(np.nanmedian(f)), 2), "triangulation_px": round(float(np.nanmedian(t_)), 2),
                         "ratio": round(float(np.nanmedian(f) / max(np.nanmedian(t_), 1e-6)), 3)}
    report["keypoint_residuals"] = ratios
    report["keypoint_residual_ratio_max"] = max(v["ratio"] for v in ratios.values())
    if "wall_s" in report["detect"]:
        report["detect_plus_fit_wall_s"] = round(report["detect"]["wall_s"] + report["fit_wall_s"], 1)
    report["overlay"] = str(overlay_pictures(Path(out), a.work, a.overlay_frame, seq.camera_names))
    (a.work / "report.json").write_text(json.dumps(report, indent=2))
    print(json.dumps({k: report[k] for k in ("cameras_aligned_by_joints", "joints_vs_triangulation_cm", "targets",
                                             "keypoint_residual_ratio_max")}, indent=2))
    print("per keypoint (fit px / triangulation px = ratio):", ", ".join(
        f"{n} {v['fit_px']:.0f}/{v['triangulation_px']:.0f}={v['ratio']:.2f}" for n, v in ratios.items()))
    print(f"wrote {a.work / 'report.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
