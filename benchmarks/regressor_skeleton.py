"""Benchmark (not a test): the keypoint regressor on keypoints placed by another skeleton.

    python benchmarks/regressor_skeleton.py --data data/bandai2_processed --bvh DIR [--bvh DIR ...]
        [--weights PATH] [--clips 30] [--views 8] [--frames 150] [--seed 0] [--json out.json] [--md out.md]

Real detectors do not put their points where the body model's joints are, and a mocap
skeleton does not either: Bandai-Namco's shoulders sit 8 cm, its neck 9 cm and its hip joints 4 cm
from the stand-in's (measured on the retargeted clips). This benchmark measures how the
regressor transfers to such keypoints, on clips it never trained on (the checkpoint's TEST split
of ``--data``, e.g. dataset-2 takes 001-003), each with its original BVH (found by name in a
``--bvh`` folder).

Per clip, ``--frames`` frames, ``--views`` random cameras drawn by the regressor's own view
sampler (``regressor/synthesis.py``: distance, height, roll, focal, moving cameras, as in
training), seen through two sets of points, with the same cameras and noise draws:

- ``body``: every point from the retargeted stand-in body (the points training renders, without
  its per-sequence placement offsets);
- ``skeleton``: the 12 joint points (neck, shoulders, elbows, wrists, hips, knees, ankles) at the
  BVH skeleton's joints (the bandai preset's SMPL-joint -> BVH-joint table), the mid-hip between
  its hips (as BODY_25 defines it), the surface points a skeleton lacks (face, toes, heels) from
  the body.

Two noise conditions: ``gaussian`` (training's per-sequence noise ranges) and ``real`` (synth's
model of real detections). Per view and frame with an estimate: the up-vector error (deg, the
issue-20 target: median < 5 deg on the unseen skeleton), root orientation error (deg) and
PA-MPJPE (cm) against the stand-in body; median, 90th percentile and the share of frames over
10 deg of up error, overall and for low (< 2 m) and high cameras.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from regressor import held_out_clips  # noqa: E402

from smartmocap.body.model import load_body_model  # noqa: E402
from smartmocap.body.skeleton import JOINT_INDEX  # noqa: E402
from smartmocap.data.amass import read_amass  # noqa: E402
from smartmocap.data.bvh import read_bvh  # noqa: E402
from smartmocap.data.retarget import bvh_world, load_mapping  # noqa: E402
from smartmocap.geometry import rotations as rot  # noqa: E402
from smartmocap.regressor.evaluate import view_errors  # noqa: E402
from smartmocap.regressor.infer import regress_keypoints  # noqa: E402
from smartmocap.regressor.layout import UNION_FORMAT, UNION_NAMES, format_mask  # noqa: E402
from smartmocap.regressor.model import load_regressor  # noqa: E402
from smartmocap.regressor.synthesis import ViewSamplerConfig, body_keypoints, detect_points, sample_cameras, union_regressor  # noqa: E402
from smartmocap.train.checkpoint import load_checkpoint  # noqa: E402

DEFAULT_WEIGHTS = Path(__file__).resolve().parent.parent / "smartmocap" / "assets" / "keypoint_regressor.pt"
JOINT_POINTS = {  # union point -> SMPL joint whose BVH counterpart carries it
    "neck": "neck",
    **{f"{s}_{p}": f"{s}_{p}" for s in ("left", "right") for p in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")},
}
METRICS = ("up_deg", "orient_deg", "pa_mpjpe_cm")


def clip_points(npz: Path, bvh_path: Path, mapping, body_model, regressor, frames: int) -> dict | None:
    """Stand-in joints ``(T, 22, 3)``, ``global_orient (T, 3, 3)``, union points of the body and of the
    skeleton ``(T, 28, 3)``, world Z-up metres; None when the BVH and the clip do not line up."""
    clip = read_amass(npz)
    bvh = read_bvh(bvh_path)
    pos, _ = bvh_world(bvh, mapping, 30.0)
    T = min(frames, clip.poses.shape[0], pos.shape[0])
    go = rot.axis_angle_to_matrix(torch.as_tensor(clip.poses[:T, :3], dtype=torch.float64))
    bp = rot.axis_angle_to_matrix(torch.as_tensor(clip.poses[:T, 3:66], dtype=torch.float64).reshape(T, 21, 3))
    betas = torch.as_tensor(clip.betas[:body_model.num_betas], dtype=torch.float64)[None]
    with torch.no_grad():
        joints, pts = body_keypoints(body_model, regressor, betas, go, bp, torch.as_tensor(clip.trans[:T]))
    joints, pts = joints.double(), pts.double()
    skel = pts.clone()
    by_smpl = {t.smpl: t.blend for t in mapping.targets}
    for name, smpl in JOINT_POINTS.items():
        blend = by_smpl[JOINT_INDEX[smpl]]
        skel[:, UNION_NAMES.index(name)] = sum(w * pos[:T, bvh.joint_index(b)] for b, w in blend.items())
    hips = [UNION_NAMES.index(n) for n in ("left_hip", "right_hip")]
    skel[:, UNION_NAMES.index("mid_hip")] = skel[:, hips].mean(1)  # BODY_25's mid-hip: between the hips
    gap = (skel[:, UNION_NAMES.index("left_knee")] - joints[:, JOINT_INDEX["left_knee"]]).norm(dim=-1).median()
    if float(gap) > 0.10:  # frames not aligned (a clip trimmed at import)
        return None
    return {"joints": joints, "global_orient": go, "body": pts, "skeleton": skel}


def run(args) -> dict:
    ck = load_checkpoint(args.weights)
    train_cfg = ck.get("config", {})
    model = load_regressor(args.weights)
    body_model = load_body_model("standin")
    regressor = union_regressor(body_model)
    mapping = load_mapping("bandai")
    _, clips = held_out_clips(Path(args.data), train_cfg, args.clips, args.seed)
    mask = format_mask("BODY_25")
    errs: dict = {}
    heights: dict = {}
    used = []
    for ci, npz in enumerate(tqdm(clips, desc="clips", file=sys.stderr)):
        bvh_path = next((Path(d) / f"{npz.stem}.bvh" for d in args.bvh if (Path(d) / f"{npz.stem}.bvh").is_file()), None)
        if bvh_path is None:
            continue
        pts = clip_points(npz, bvh_path, mapping, body_model, regressor, args.frames)
        if pts is None:
            continue
        used.append(npz.stem)
        for noise in ("gaussian", "real"):
            vcfg = ViewSamplerConfig(real_noise=1.0 if noise == "real" else 0.0)
            cam_rng = np.random.default_rng([args.seed, ci])
            pelvis = np.repeat(pts["joints"][None, :, 0].numpy(), args.views, 0)  # (V, T, 3)
            cams = sample_cameras(pelvis, vcfg, cam_rng)
            centre_z = -np.einsum("btji,btj->bti", cams["R_w2c"], cams["t_w2c"])[..., 2].mean(1)  # (V,)
            for points in ("body", "skeleton"):
                det = detect_points(pts[points][None].expand(args.views, -1, -1, -1).contiguous(), cams, vcfg,
                                    np.random.default_rng([args.seed, ci, 1]), fmt_mask=mask)
                views = regress_keypoints(model, det["kp2d_obs"].numpy(), UNION_FORMAT, cams["K"])
                for v, view in enumerate(views):
                    R = cams["R_w2c"][v]
                    joints_c = np.einsum("tij,tkj->tki", R, pts["joints"].numpy()) + cams["t_w2c"][v][:, None]
                    truth = {"joints_c": joints_c, "global_orient_c": R @ pts["global_orient"].numpy(),
                             "up_c": R[:, :, 2], "transl_c": joints_c[:, 0]}
                    e = view_errors(view, truth, body_model)
                    for m in METRICS:
                        errs.setdefault((noise, points), {}).setdefault(m, []).append(e[m])
                    heights.setdefault((noise, points), []).append(np.full(len(e["up_deg"]), centre_z[v]))
    rows = []
    for (noise, points), d in errs.items():
        h = np.concatenate(heights[(noise, points)])
        for band, sel in (("all", np.ones_like(h, dtype=bool)), ("low (< 2 m)", h < 2.0), ("high (>= 2 m)", h >= 2.0)):
            row = {"noise": noise, "points": points, "cameras": band, "frames": int(sel.sum())}
            for m in METRICS:
                x = np.concatenate(d[m])[sel]
                row[m] = {"median": float(np.median(x)), "p90": float(np.percentile(x, 90))} if x.size else None
            up = np.concatenate(d["up_deg"])[sel]
            row["up_over_10deg_pct"] = float((up > 10).mean() * 100) if up.size else None
            rows.append(row)
    return {"rows": rows, "clips": used, "weights": str(args.weights), "views": args.views, "frames": args.frames,
            "seed": args.seed}


def markdown(res: dict) -> str:
    head = "| noise | points | cameras | frames | up deg (median / p90) | up > 10 deg | root orient deg | PA-MPJPE cm |"
    lines = [head, "|" + "---|" * 8]
    def f(r, m):
        return "-" if r[m] is None else f"{r[m]['median']:.1f} / {r[m]['p90']:.1f}"
    for r in res["rows"]:
        lines.append(f"| {r['noise']} | {r['points']} | {r['cameras']} | {r['frames']} | {f(r, 'up_deg')} | "
                     f"{r['up_over_10deg_pct']:.1f} % | {f(r, 'orient_deg')} | {f(r, 'pa_mpjpe_cm')} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="processed clips folder (AMASS-layout .npz) with a test split")
    ap.add_argument("--bvh", action="append", required=True, help="folder of the clips' original BVH files")
    ap.add_argument("--weights", default=str(DEFAULT_WEIGHTS), help="regressor checkpoint")
    ap.add_argument("--clips", type=int, default=30, help="held-out clips (a seeded sample)")
    ap.add_argument("--views", type=int, default=8, help="random cameras per clip")
    ap.add_argument("--frames", type=int, default=150, help="frames per clip (from its start)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--md", help="write the markdown table here")
    args = ap.parse_args(argv)
    torch.set_num_threads(max(1, torch.get_num_threads()))
    res = run(args)
    res["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                   cwd=Path(__file__).parent).stdout.strip()
    res["machine"] = f"{platform.machine()}, {torch.get_num_threads()} threads"
    md = markdown(res)
    print(md)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    if args.md:
        Path(args.md).write_text(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
