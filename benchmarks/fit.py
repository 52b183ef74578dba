"""Benchmark of the fitter (not a test): world-aligned accuracy and time on synthetic scenes of
held-out clips, against the calibrated oracle, the fit without motion prior, and the peer a user
would otherwise use (multi-view structure from motion on the keypoints + triangulation).

    python benchmarks/fit.py --data data/bandai_processed --data data/bandai2_processed \
        [--clips 1] [--frames 150] [--rigs rich phones drones mono-static mono-moving] \
        [--variants default known no_prior] [--config configs/fit/default.yaml] [--json out.json] [--md out.md]

Clips: per ``--data`` folder its held-out clips (the shipped motion prior's split: the TEST
split where the folder has one, e.g. Bandai-Namco dataset-2 takes 001-003, else the validation
split), ``--clips`` of them, a seeded sample. Each clip becomes one scene per rig (``smartmocap
synth``, ``--noise-model`` noise (default: synth's, the real model), BODY_25).
Variants: ``default`` (the config), ``known`` (the same with the
true cameras written into cameras.yaml and ``--known-cameras``: the oracle), ``no_prior``
(``w_motion = 0`` in every phase), ``authors`` (``configs/fit/authors.yaml``; slow). The peer
(``mvg``) runs where two or more cameras are static: ``fitting/mvg.py`` relative cameras and
triangulated keypoints, aligned to the truth by a similarity on the triangulated keypoints.

Metrics (``smartmocap/eval/world.py``: one similarity transform over all frames' joints, its
scale reported): W-MPJPE and PA-MPJPE (cm), MPE (root position, cm), MOE (root orientation,
rad), MCPE / MCOE (static camera centres (cm) and orientations (rad)), moving-camera centres and
orientations, seconds per frame.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from smartmocap import config
from smartmocap.data.clips import find_clips
from smartmocap.data.windows import assign_splits
from smartmocap.eval.world import world_errors
from smartmocap.fitting.config import FitConfig
from smartmocap.fitting.fit import fit
from smartmocap.io.results import load_result
from smartmocap.synth.scene import SynthConfig, make_scene

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = ROOT / "smartmocap" / "fitting" / "default.yaml"
AUTHORS_CONFIG = ROOT / "configs" / "fit" / "authors.yaml"
RIGS = ("rich", "phones", "drones", "mono-static", "mono-moving")
VARIANTS = ("default", "known", "no_prior", "authors")


def held_out(folder: Path, n: int, seed: int) -> tuple[str, list[Path]]:
    from smartmocap.priors import load_default_motion_prior

    tc = load_default_motion_prior().train_config or {}
    split = assign_splits(find_clips(folder), tc.get("val_fraction", 0.2), tc.get("split_seed", 0),
                          tc.get("val_pool", ["*"]), tc.get("test_clips", []))
    name, clips = ("test", split["test"]) if split["test"] else ("val", split["val"])
    pick = sorted(np.random.default_rng(seed).choice(len(clips), size=min(n, len(clips)), replace=False).tolist())
    return name, [clips[i] for i in pick]


def with_known_cameras(scene: Path, out: Path) -> Path:
    """A copy of ``scene`` whose cameras.yaml holds the true extrinsics."""
    import shutil

    from smartmocap.io.cameras_yaml import read_cameras_yaml, write_cameras_yaml

    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(scene, out)
    gt = np.load(scene / "gt.npz")
    seq_cfg = read_cameras_yaml(out / "cameras.yaml")
    for c, name in enumerate(gt["camera_names"]):
        spec = seq_cfg.cameras[str(name)]
        R, t = gt["R_w2c"][c].astype(np.float64), gt["t_w2c"][c].astype(np.float64)
        spec.R_w2c, spec.t_w2c = (R, t) if spec.moving else (R[0], t[0])
    (out / "cameras.yaml").unlink()
    write_cameras_yaml(out / "cameras.yaml", seq_cfg)
    return out


def fit_config(variant: str, seq: Path, out: Path, base: Path) -> FitConfig:
    cfg = config.load(FitConfig, AUTHORS_CONFIG if variant == "authors" else base,
                      overrides={"sequence": str(seq), "out": str(out), "overwrite": True, "progress": False,
                                 "known_cameras": variant == "known"})
    if variant == "no_prior":
        from dataclasses import replace

        for stage in (cfg.chunks, cfg.stitched, cfg.final):
            for ph in stage.phases:
                ph.weights = replace(ph.weights, w_motion=0.0)
    cfg.validate()
    return cfg


def summarize_fit(res, gt) -> dict:
    e = world_errors(res, gt)
    moving = np.asarray(gt["moving"], dtype=bool)
    cp, co = np.asarray(e["camera_position_cm"]), np.asarray(e["camera_orientation_rad"])
    return {"w_mpjpe_cm": e["w_mpjpe_cm"], "pa_mpjpe_cm": e["pa_mpjpe_cm"], "scale": e["scale"],
            "mpe_cm": e["root_position_cm"], "moe_rad": e["root_orientation_rad"],
            "mcpe_cm": float(cp[~moving].mean()) if (~moving).any() else float("nan"),
            "mcoe_rad": float(co[~moving].mean()) if (~moving).any() else float("nan"),
            "moving_cam_cm": float(cp[moving].mean()) if moving.any() else float("nan"),
            "moving_cam_rad": float(co[moving].mean()) if moving.any() else float("nan")}


def peer_mvg(scene: Path, seed: int) -> dict | None:
    """Structure from motion on the keypoints + triangulation, aligned on the triangulated keypoints."""
    from smartmocap.fitting.data import FitData
    from smartmocap.fitting.mvg import relative_cameras
    from smartmocap.geometry.align import procrustes
    from smartmocap.geometry.rotations import geodesic_angle
    from smartmocap.io.sequence import load_sequence

    gt = np.load(scene / "gt.npz")
    moving = np.asarray(gt["moving"], dtype=bool)
    if (~moving).sum() < 2:
        return None
    seq = load_sequence(scene)
    data = FitData.from_sequence(seq)
    kp = torch.cat([data.kp2d, data.conf[..., None]], -1).numpy()
    t0 = time.time()
    r = relative_cameras(kp, data.K.numpy(), data.dist.numpy(), moving, rng=np.random.default_rng(seed),
                         keypoint_format=data.keypoint_format)
    secs = time.time() - t0
    est, true = r.points_w.reshape(-1, 3), gt["keypoints3d"].reshape(-1, 3)
    ok = np.isfinite(est).all(-1) & np.isfinite(true).all(-1)
    s, R, t = procrustes(torch.as_tensor(est[ok]), torch.as_tensor(true[ok]))
    s, R, t = float(s), R.numpy(), t.numpy()
    ce = -np.einsum("ctji,ctj->cti", r.R_w2c, r.t_w2c)
    cg = -np.einsum("ctji,ctj->cti", gt["R_w2c"], gt["t_w2c"])
    ca = s * ce @ R.T + t
    pos = np.linalg.norm(ca - cg, axis=-1).mean(-1) * 100
    rot = geodesic_angle(torch.as_tensor(r.R_w2c @ R.T), torch.as_tensor(gt["R_w2c"].astype(np.float64))).mean(-1).numpy()
    kp_err = np.linalg.norm(s * est[ok] @ R.T + t - true[ok], axis=-1).mean() * 100
    return {"w_mpjpe_cm": float(kp_err), "scale": s, "mcpe_cm": float(pos[~moving].mean()),
            "mcoe_rad": float(rot[~moving].mean()),
            "moving_cam_cm": float(pos[moving].mean()) if moving.any() else float("nan"),
            "moving_cam_rad": float(rot[moving].mean()) if moving.any() else float("nan"),
            "s_per_frame": secs / len(gt["frame_ids"])}


KEYS = ("w_mpjpe_cm", "pa_mpjpe_cm", "scale", "mpe_cm", "moe_rad", "mcpe_cm", "mcoe_rad", "moving_cam_cm",
        "moving_cam_rad", "s_per_frame")


def stamp() -> dict:
    """The machine and commit a benchmark ran on (its JSON's ``machine`` and ``commit``)."""
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT)
    return {"machine": f"{platform.machine()}, {torch.get_num_threads()} torch threads, torch {torch.__version__}",
            "commit": commit.stdout.strip()}


def write_outputs(res: dict, table: str, json_path: Path | None, md_path: Path | None) -> int:
    """Print the markdown ``table`` and write ``res`` / the table where asked; returns 0."""
    print(table)
    if json_path:
        json_path.write_text(json.dumps(res, indent=2) + "\n")
    if md_path:
        md_path.write_text(table + "\n")
    return 0


def mean_rows(rows: list[dict]) -> dict:
    return {k: float(np.nanmean([r.get(k, np.nan) for r in rows])) for k in KEYS if any(k in r for r in rows)}


def md_table(res: dict) -> str:
    head = ("| split | rig | variant | W-MPJPE cm | PA-MPJPE cm | scale | MPE cm | MOE rad | MCPE cm | MCOE rad | "
            "moving cam cm / rad | s/frame |")
    lines = [head, "|" + "---|" * 12]
    f = lambda v, d=1: "-" if v is None or not np.isfinite(v) else f"{v:.{d}f}"  # noqa: E731
    for split, rigs in res["results"].items():
        for rig, variants in rigs.items():
            for var, m in variants.items():
                lines.append(f"| {split} | {rig} | {var} | {f(m.get('w_mpjpe_cm'))} | {f(m.get('pa_mpjpe_cm'))} | "
                             f"{f(m.get('scale'), 2)} | {f(m.get('mpe_cm'))} | {f(m.get('moe_rad'), 3)} | "
                             f"{f(m.get('mcpe_cm'))} | {f(m.get('mcoe_rad'), 3)} | "
                             f"{f(m.get('moving_cam_cm'))} / {f(m.get('moving_cam_rad'), 3)} | {f(m.get('s_per_frame'), 2)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, action="append")
    ap.add_argument("--clips", type=int, default=1, help="held-out clips per folder")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--rigs", nargs="+", default=list(RIGS), choices=RIGS)
    ap.add_argument("--variants", nargs="+", default=["default", "known", "no_prior"], choices=VARIANTS)
    ap.add_argument("--no-peer", action="store_true", help="skip the multi-view geometry peer")
    ap.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="the fit config of the default variant")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise-model", default="real", choices=["gaussian", "real"],
                    help="synth's detection noise: real (measured on MediaPipe detections, synth's default) or the older gaussian")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--md", type=Path, default=None)
    args = ap.parse_args(argv)

    torch.set_num_threads(2)
    t_all = time.time()
    work = Path(args.workdir or tempfile.mkdtemp(prefix="bench_fit_"))
    sets = {}
    for folder in args.data:
        split, clips = held_out(folder, args.clips, args.seed)
        sets[f"{folder.name}:{split}"] = clips
    results: dict = {}
    per_scene: list = []
    total = sum(len(c) for c in sets.values()) * len(args.rigs)
    bar = tqdm(total=total, desc="scenes", unit="scene")
    for set_name, clips in sets.items():
        results[set_name] = {}
        rows: dict = {rig: {v: [] for v in args.variants + ([] if args.no_peer else ["mvg peer"])} for rig in args.rigs}
        for i, clip in enumerate(clips):
            for j, rig in enumerate(args.rigs):
                scene = work / f"{set_name.replace(':', '_')}_{i}_{rig}"
                make_scene(SynthConfig(out=str(scene), rig=rig, motion=str(clip), frames=args.frames,
                                       seed=args.seed * 1000 + i * 10 + j, overwrite=True, noise_model=args.noise_model))
                gt = np.load(scene / "gt.npz")
                T = len(gt["frame_ids"])
                for var in args.variants:
                    seq = with_known_cameras(scene, work / (scene.name + "_known")) if var == "known" else scene
                    out = work / f"{scene.name}_fit_{var}"
                    t0 = time.time()
                    fit(fit_config(var, seq, out, args.config))
                    m = summarize_fit(load_result(out / "result.npz"), gt)
                    m["s_per_frame"] = (time.time() - t0) / T
                    rows[rig][var].append(m)
                    per_scene.append({"set": set_name, "clip": clip.stem, "rig": rig, "variant": var, **m})
                if not args.no_peer:
                    p = peer_mvg(scene, args.seed)
                    if p is not None:
                        rows[rig]["mvg peer"].append(p)
                        per_scene.append({"set": set_name, "clip": clip.stem, "rig": rig, "variant": "mvg peer", **p})
                bar.update(1)
        for rig in args.rigs:
            results[set_name][rig] = {v: mean_rows(r) for v, r in rows[rig].items() if r}
    bar.close()
    res = {"config": {"data": [str(d) for d in args.data], "clips": args.clips, "frames": args.frames,
                      "rigs": args.rigs, "variants": args.variants, "config": str(args.config), "seed": args.seed,
                      "noise_model": args.noise_model,
                      "clip_names": {k: [p.stem for p in v] for k, v in sets.items()}},
           **stamp(), "results": results, "scenes": per_scene, "runtime_s": time.time() - t_all}
    return write_outputs(res, md_table(res), args.json, args.md)


if __name__ == "__main__":
    sys.exit(main())
