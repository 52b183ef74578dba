"""Benchmark of the keypoint-to-body regressor (not a test): per-view errors on synthetic scenes
made with ``smartmocap synth`` from clips held out of training, and inference time.

    python benchmarks/regressor.py --data data/bandai_processed --data data/bandai2_processed
        [--weights PATH] [--clips 6] [--frames 150] [--rigs rich phones drones mono-static mono-moving]
        [--json out.json] [--md out.md] [--workdir DIR]

Clips: per ``--data`` folder, its held-out clips under the split the weights were trained with
(the checkpoint's ``val_fraction``, ``split_seed``, ``val_pool``, ``test_clips``): the TEST split
(e.g. Bandai-Namco dataset-2 takes 001-003) when the folder has one, else its validation split
(dataset-1's held-out clips); ``--clips`` of them, a seeded sample. Each clip is made into one
scene per rig (``--frames`` frames at 30 fps, ``smartmocap synth``'s BODY_25 detections), under
four detection conditions: ``default`` (synth's defaults: the ``real`` noise model measured on
MediaPipe detections, 2 % drops, 1 % outliers), ``gaussian`` (the earlier default, 2 px at
confidence 1), ``gaussian_x2`` (4 px) and ``drop_30`` (the real model, 30 % of the keypoints dropped).

Per view and frame with an estimate (``smartmocap/regressor/evaluate.py``): PA-MPJPE and
root-relative MPJPE (cm, 22 joints), root orientation error in the camera frame (deg), up-vector
error (deg), relative depth error (%). Reported: median and mean over all scored frames of a
(split, condition) and per rig, the share of frames with an estimate, and the targets (PA-MPJPE
< 6 cm, up median < 5 deg, root orientation median < 10 deg, depth median < 10 %). Inference time:
the network on 300 frames x 4 views (``regress_keypoints``), median of 5 runs after a warm-up.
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

from smartmocap.body.model import load_body_model
from smartmocap.data.clips import find_clips
from smartmocap.data.windows import assign_splits
from smartmocap.io.sequence import load_sequence
from smartmocap.regressor.evaluate import METRICS, view_errors, view_truth
from smartmocap.regressor.infer import regress_keypoints, regress_sequence
from smartmocap.regressor.model import load_regressor
from smartmocap.synth.scene import SynthConfig, make_scene
from smartmocap.train.checkpoint import load_checkpoint

DEFAULT_WEIGHTS = Path(__file__).resolve().parent.parent / "smartmocap" / "assets" / "keypoint_regressor.pt"
RIGS = ("rich", "phones", "drones", "mono-static", "mono-moving")
CONDITIONS = {"default": {}, "gaussian": {"noise_model": "gaussian", "noise_px": 2.0},
              "gaussian_x2": {"noise_model": "gaussian", "noise_px": 4.0}, "drop_30": {"drop": 0.3}}
TARGETS = {"pa_mpjpe_cm": 6.0, "up_deg": 5.0, "orient_deg": 10.0, "depth_pct": 10.0}


def held_out_clips(folder: Path, train_cfg: dict, n: int, seed: int) -> tuple[str, list[Path]]:
    paths = find_clips(folder)
    split = assign_splits(paths, train_cfg.get("val_fraction", 0.2), train_cfg.get("split_seed", 0),
                          train_cfg.get("val_pool", ["*"]), train_cfg.get("test_clips", []))
    name, clips = ("test", split["test"]) if split["test"] else ("val", split["val"])
    rng = np.random.default_rng(seed)
    pick = sorted(rng.choice(len(clips), size=min(n, len(clips)), replace=False).tolist())
    return name, [clips[i] for i in pick]


def naive_views(seq) -> list:
    """The baseline a user has without a regressor: the image's up as the world's up, a 1.7 m
    body filling the detection box (depth = 1.7 / box scale, the pelvis at the box centre), the
    rest pose upright and facing the camera, zero betas."""
    from smartmocap.regressor.estimates import ViewEstimate
    from smartmocap.regressor.layout import to_union
    from smartmocap.regressor.normalize import normalize_keypoints

    out = []
    facing = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]], np.float32)
    for c, name in enumerate(seq.camera_names):
        kp = to_union(torch.as_tensor(seq.kp2d_obs[c]), seq.keypoint_format)
        _, box, ok = normalize_keypoints(kp[None], torch.as_tensor(seq.cameras[name].K, dtype=torch.float32)[None])
        box, ok = box[0].numpy(), ok[0].numpy()
        T = len(ok)
        z = 1.7 / np.exp(box[:, 2])
        transl = np.stack([box[:, 0] * z, box[:, 1] * z, z], -1).astype(np.float32)
        up = np.tile(np.array([0.0, -1.0, 0.0], np.float32), (T, 1))
        v = ViewEstimate(global_orient_c=np.tile(facing, (T, 1, 1)), transl_c=transl,
                         body_pose=np.tile(np.eye(3, dtype=np.float32), (T, 21, 1, 1)), betas=np.zeros(10, np.float32),
                         up_c=up, conf=ok.astype(np.float32))
        out.append(v)
    return out


def summarize(errs: list[dict[str, np.ndarray]]) -> dict[str, float]:
    out: dict[str, float] = {}
    for k in METRICS:
        v = np.concatenate([e[k] for e in errs]) if errs else np.zeros(0)
        out[f"{k}_median"] = float(np.median(v)) if v.size else float("nan")
        out[f"{k}_mean"] = float(v.mean()) if v.size else float("nan")
    out["coverage"] = float(np.mean([float(e["coverage"]) for e in errs])) if errs else float("nan")
    out["views"] = float(len(errs))
    out["frames"] = float(sum(len(e["frames"]) for e in errs))
    return out


def inference_time(model, frames: int = 300, views: int = 4, runs: int = 5) -> float:
    g = np.random.default_rng(0)
    kp = np.zeros((views, frames, 25, 3), np.float32)
    kp[..., :2] = g.uniform(400, 1400, (views, frames, 25, 2))
    kp[..., 2] = 0.9
    K = np.tile(np.array([[1400.0, 0, 960], [0, 1400.0, 540], [0, 0, 1]]), (views, 1, 1))
    regress_keypoints(model, kp, "BODY_25", K)
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        regress_keypoints(model, kp, "BODY_25", K)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def md_table(res: dict) -> str:
    lines = ["| split | condition | rig | views | frames w/ estimate | PA-MPJPE cm (median / mean) | MPJPE cm | "
             "root orient deg | up deg | depth % |", "|---|---|---|---|---|---|---|---|---|---|"]
    for split, conds in res["results"].items():
        for cond, rigs in conds.items():
            for rig, s in rigs.items():
                cells = [f"{s[k + '_median']:.1f} / {s[k + '_mean']:.1f}" for k in METRICS]
                lines.append(f"| {split} | {cond} | {rig} | {int(s['views'])} | {100 * s['coverage']:.0f} % | "
                             + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, action="append", help="processed clip folder (repeatable)")
    ap.add_argument("--weights", type=Path, default=DEFAULT_WEIGHTS, help="regressor weights (default: shipped)")
    ap.add_argument("--clips", type=int, default=6, help="held-out clips per folder")
    ap.add_argument("--frames", type=int, default=150, help="frames per scene")
    ap.add_argument("--rigs", nargs="+", default=list(RIGS), choices=RIGS)
    ap.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=list(CONDITIONS))
    ap.add_argument("--seed", type=int, default=0, help="clip sample and scene seeds")
    ap.add_argument("--workdir", type=Path, default=None, help="where scenes are written (default: a temp folder)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--md", type=Path, default=None)
    args = ap.parse_args(argv)

    torch.set_num_threads(2)
    t0 = time.time()
    model = load_regressor(args.weights)
    train_cfg = load_checkpoint(args.weights)["config"]
    body = load_body_model(train_cfg.get("body_model", "standin"))
    sets = {}
    for folder in args.data:
        split, clips = held_out_clips(folder, train_cfg, args.clips, args.seed)
        sets[f"{folder.name}:{split}"] = clips
    work = Path(args.workdir or tempfile.mkdtemp(prefix="bench_regressor_"))
    results: dict = {}
    total = sum(len(c) for c in sets.values()) * len(args.rigs) * len(args.conditions)
    bar = tqdm(total=total, desc="scenes", unit="scene")
    for set_name, clips in sets.items():
        results[set_name] = {}
        for cond in args.conditions:
            per_rig: dict[str, list] = {r: [] for r in args.rigs}
            naive: list = []
            for i, clip in enumerate(clips):
                for j, rig in enumerate(args.rigs):
                    out = work / f"{set_name.replace(':', '_')}_{cond}_{i}_{rig}"
                    make_scene(SynthConfig(out=str(out), rig=rig, motion=str(clip), frames=args.frames,
                                           seed=args.seed * 1000 + i * 10 + j, overwrite=True, **CONDITIONS[cond]))
                    seq = load_sequence(out)
                    views, _ = regress_sequence(seq, model=model, use_pare=False)
                    gt = np.load(out / "gt.npz")
                    for c, v in enumerate(views):
                        per_rig[rig].append(view_errors(v, view_truth(gt, c), body))
                    if cond == "default":
                        for c, v in enumerate(naive_views(seq)):
                            naive.append(view_errors(v, view_truth(gt, c), body))
                    bar.update(1)
            results[set_name][cond] = {rig: summarize(e) for rig, e in per_rig.items()}
            results[set_name][cond]["all"] = summarize([x for e in per_rig.values() for x in e])
            if naive:
                results[set_name][cond]["naive baseline, all"] = summarize(naive)
    bar.close()
    res = {
        "config": {"weights": str(args.weights), "data": [str(d) for d in args.data], "clips": args.clips,
                   "frames": args.frames, "rigs": args.rigs, "conditions": args.conditions, "seed": args.seed,
                   "clip_names": {k: [p.stem for p in v] for k, v in sets.items()}},
        "machine": f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} torch threads, "
                   f"python {platform.python_version()}, torch {torch.__version__}",
        "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                 cwd=Path(__file__).parent).stdout.strip(),
        "inference_s_300x4": inference_time(model),
        "targets": TARGETS,
        "results": results,
        "runtime_s": time.time() - t0,
    }
    print(md_table(res))
    print(f"inference, 300 frames x 4 views: {res['inference_s_300x4'] * 1000:.1f} ms")
    for set_name, conds in results.items():
        a = conds.get("default", {}).get("all")
        if a:
            met = {k: a[f"{k}_median"] < t for k, t in TARGETS.items()}
            print(f"{set_name} default, targets met (median): {met}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")
    if args.md:
        args.md.write_text(md_table(res) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
