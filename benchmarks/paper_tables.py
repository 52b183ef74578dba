"""Benchmark (not a test): the paper's Table I and Table II, and a robustness sweep, on synthetic
scenes of held-out Bandai-Namco clips.

    python benchmarks/paper_tables.py --data data/bandai_processed --data data/bandai2_processed \
        [--clips 1] [--frames 150] [--tables I II robustness] [--robust-rigs phones rich] \
        [--authors-frames 50] [--workdir DIR [--resume]] [--json out.json] [--md out.md] [--seed 0]
    python benchmarks/paper_tables.py --data data/bandai_processed --quick --md /tmp/q.md   # smoke test

Scenes: per ``--data`` folder ``--clips`` of its held-out clips (``benchmarks/fit.py``
``held_out``: the motion prior's TEST split where the folder has one, else its validation split),
each made into scenes with ``smartmocap synth`` (``make_scene``; BODY_25, the default detections
unless the sweep changes them). Every fit uses ``smartmocap/fitting/default.yaml`` unless the row
says otherwise, and is evaluated with ``smartmocap/eval/metrics.py`` ``evaluate`` (the paper's
section IV-B: both sequences in the ground frame of the first evaluated frame, the first 10
frames skipped, MCPE / MCOE over the static cameras only as in the paper's Table I).

- **Table I**: the ``rich`` rig (7 static cameras + 1 handheld moving camera, RICH's layout) fitted
  with the camera subsets C1; C1,8; C1,2,8; ...; C1..8 of the same scene (``FitConfig.cameras``).
  The paper's cameras 1-7 are RICH's static cameras and its camera 8 the moving one; the rig's
  cameras are mapped the same way (its static cameras in order = C1..C7, its moving camera = C8;
  checked on every scene, written to the output).
- **Table II**: monocular (C1) and all eight cameras (C1..8) of the same ``rich`` scenes, for this
  project's default, the oracle (``known``: the true cameras written into cameras.yaml and held
  fixed), the fit without motion prior (``no_prior``: ``w_motion = 0`` in every phase), the
  authors' schedule (``configs/fit/authors.yaml``, ~25x slower: fitted on the first
  ``--authors-frames`` frames only, with the default on the same cut beside it) and the peer a
  user would otherwise use (``mvg peer``: multi-view structure from motion on the keypoints +
  triangulation, ``fitting/mvg.py``; needs two or more static cameras, so C1..8 only; it has no
  body: its cameras and triangulated keypoints are aligned to the truth by one similarity on those
  keypoints, its W-MPJPE is over the BODY_25 keypoints). Seconds per frame: wall time of the fit /
  frames fitted.
- **Robustness**: one rig per ``--robust-rigs`` entry (default ``phones``), all cameras; one factor
  at a time varied from the scene defaults: the noise model (real, the default, against the
  gaussian model of earlier tables), gaussian pixel noise 0-16 px, dropped joints 0-40 %, outlier
  rate 0-10 %, a distractor person. The scenes of one clip share motion and cameras (the
  synthesizer's independent random streams), so only the varied factor changes.

Aggregation over clips: the mean over clips of each clip's mean; the ``±`` is the std over all
evaluated frames of all clips (pooled; MPVPE: over vertices), the paper's convention for one
sequence. MCPE / MCOE have no ``±`` (the paper shows none).

The paper's own numbers (RICH, real footage and real detections) are written beside ours for
reference; ours are on synthetic scenes with simulated detections, so they are not comparable
one to one.

``--quick``: 1 clip, 40 frames, iterations / 10 (the authors' / 100), authors on 30 frames: a
smoke test of the whole pipeline, not a measurement. ``--workdir DIR --resume`` reuses the scenes
and fits a previous run left in DIR (matched by their settings and resolved configs).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib.util
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from smartmocap.eval.metrics import SKIP_FRAMES, evaluate, match_truth, mean_std
from smartmocap.fitting.fit import fit
from smartmocap.io.results import load_result
from smartmocap.synth.scene import SynthConfig, make_scene

ROOT = Path(__file__).resolve().parent.parent


def _load_bench_fit():
    """``benchmarks/fit.py`` as a module (held_out, with_known_cameras, fit_config, peer_mvg)."""
    path = ROOT / "benchmarks" / "fit.py"
    spec = importlib.util.spec_from_file_location("smartmocap_bench_fit", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


BF = _load_bench_fit()

TABLES = ("I", "II", "robustness")
PAPER_METRICS = ("mcpe_cm", "mcoe_rad", "mpe_cm", "moe_rad", "ra_mpjpe_cm", "mpvpe_cm")
EXTRA_METRICS = ("w_mpjpe_cm", "pa_mpjpe_cm", "jitter_m_s3", "foot_skate_cm_s")
METRIC_HEAD = ("MCPE cm", "MCOE rad", "MPE cm", "MOE rad", "RA-MPJPE cm", "MPVPE cm", "W-MPJPE cm")

ALL8 = (1, 2, 3, 4, 5, 6, 7, 8)
TABLE_I_SUBSETS = ((1,), (1, 8), (1, 2, 8), (1, 2, 3, 8), (1, 2, 3, 4, 8), (1, 2, 3, 4, 5, 8),
                   (1, 2, 3, 4, 5, 6, 8), ALL8)
TABLE_II_SUBSETS = ((1,), ALL8)
VARIANT_LABEL = {"default": "default", "known": "oracle (known cameras)", "no_prior": "no motion prior",
                 "authors": "authors' schedule", "peer": "mvg peer (SfM + triangulation)"}

_SYNTH_DEFAULTS = SynthConfig(out="")
DEFAULT_NOISE = {"noise_model": str(_SYNTH_DEFAULTS.noise_model), "noise_px": float(_SYNTH_DEFAULTS.noise_px),
                 "drop": float(_SYNTH_DEFAULTS.drop),
                 "outliers": float(_SYNTH_DEFAULTS.outliers), "distractor": bool(_SYNTH_DEFAULTS.distractor)}
SWEEP = {"noise_model": ("gaussian", "real"), "noise_px": (0.0, 2.0, 4.0, 8.0, 12.0, 16.0), "drop": (0.0, 0.1, 0.2, 0.4),
         "outliers": (0.0, 0.02, 0.05, 0.1), "distractor": (False, True)}
FACTOR_LABEL = {"noise_model": "noise model", "noise_px": "gaussian pixel noise", "drop": "dropped joints", "outliers": "outlier rate",
                "distractor": "distractor person"}
RIG_SEED = {"rich": 1, "phones": 2, "drones": 3, "mono-static": 4, "mono-moving": 5, "static-ring": 6}

# The paper's numbers (SmartMocap.tex, RICH): label, MCPE, MCOE, (MPE, std), (MOE, std), (RA-MPJPE, std), (MPVPE, std)
PAPER_TABLE_I = (
    ("C1", 72.68, 0.20, (10.89, 7.31), (0.27, 0.10), (6.60, 4.92), (3.07, 1.45)),
    ("C1,8", 55.85, 0.14, (7.61, 4.14), (0.22, 0.06), (6.24, 5.02), (3.13, 1.50)),
    ("C1,2,8", 90.46, 0.17, (12.72, 2.93), (0.23, 0.07), (5.97, 4.91), (3.00, 1.38)),
    ("C1,2,3,8", 89.68, 0.14, (11.67, 2.59), (0.20, 0.07), (5.73, 4.80), (3.02, 1.38)),
    ("C1..4,8", 95.03, 0.16, (12.39, 2.69), (0.22, 0.07), (5.68, 4.68), (2.91, 1.30)),
    ("C1..5,8", 93.74, 0.16, (12.49, 2.74), (0.20, 0.07), (5.66, 4.65), (2.91, 1.32)),
    ("C1..6,8", 92.43, 0.17, (13.42, 2.85), (0.20, 0.06), (5.87, 4.77), (2.31, 0.92)),
    ("C1..8", 88.13, 0.18, (13.69, 3.05), (0.19, 0.06), (6.03, 4.94), (1.86, 0.79)),
)
PAPER_TABLE_II = (
    ("GLAMR (monocular)", 250.93, 0.27, (24.07, 4.96), (0.48, 0.28), (9.66, 9.51), (2.84, 1.12)),
    ("HuMoR (monocular)", 90.09, 0.17, (30.32, 8.12), (0.48, 0.39), (10.82, 8.14), (4.2, 2.09)),
    ("SmartMocap C1 (monocular)", 72.68, 0.20, (10.89, 7.31), (0.27, 0.10), (6.6, 4.92), (3.07, 1.45)),
    ("SmartMocap C1..8", 88.13, 0.18, (13.69, 3.05), (0.19, 0.06), (6.03, 4.94), (1.86, 0.79)),
)


# ---------------------------------------------------------------------------------------------
# What is run
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scene:
    """One synthetic scene: a clip, a rig and the detection settings."""

    set_name: str
    clip: str
    index: int
    rig: str
    frames: int
    seed: int
    noise_model: str = DEFAULT_NOISE["noise_model"]
    noise_px: float = DEFAULT_NOISE["noise_px"]
    drop: float = DEFAULT_NOISE["drop"]
    outliers: float = DEFAULT_NOISE["outliers"]
    distractor: bool = DEFAULT_NOISE["distractor"]

    @property
    def name(self) -> str:
        return (f"{self.index:02d}_{Path(self.clip).stem}_{self.rig}_f{self.frames}_{self.noise_model}"
                f"{f'_n{self.noise_px:g}' if self.noise_model == 'gaussian' else ''}"
                f"_d{self.drop:g}_o{self.outliers:g}{'_distractor' if self.distractor else ''}")

    def synth_config(self, out: Path) -> SynthConfig:
        return SynthConfig(out=str(out), rig=self.rig, motion=self.clip, frames=self.frames, seed=self.seed,
                           noise_model=self.noise_model, noise_px=self.noise_px, drop=self.drop, outliers=self.outliers,
                           distractor=self.distractor, overwrite=True)


@dataclass(frozen=True)
class Job:
    """One fit (or the peer) of one scene."""

    scene: Scene
    variant: str
    """default, known, no_prior, authors, or peer."""
    cams: tuple[int, ...] | None = None
    """The paper's camera numbers (rich rig only; None: every camera)."""
    frames: int | None = None
    """Fit only the first ``frames`` frames (None: all)."""

    @property
    def name(self) -> str:
        cams = "all" if self.cams is None else "c" + "-".join(map(str, self.cams))
        cut = "" if self.frames is None else f"_first{self.frames}"
        return f"{self.scene.name}__{self.variant}_{cams}{cut}"


def subset_label(cams: tuple[int, ...] | None) -> str:
    """The paper's notation: C1, C1,8, C1,2,3,8, C1..4,8, C1..8."""
    if cams is None:
        return "all"
    static = sorted(c for c in cams if c != 8)
    tail = ",8" if 8 in cams else ""
    if static == list(range(1, 8)) and tail:
        return "C1..8"
    if len(static) >= 4 and static == list(range(1, len(static) + 1)):
        return f"C1..{static[-1]}{tail}"
    return "C" + ",".join(map(str, static)) + tail


def _norm_cams(cams: tuple[int, ...] | None) -> tuple[int, ...] | None:
    return None if cams is not None and tuple(sorted(cams)) == ALL8 else cams


def plan(sets: dict[str, list[Path]], args) -> tuple[list[Job], dict]:
    """Every job of the requested tables (deduplicated) and, per table, which jobs make each row."""
    clips = [(set_name, clip) for set_name, cl in sets.items() for clip in cl]

    def scene(i: int, rig: str, **noise) -> Scene:
        set_name, clip = clips[i]
        return Scene(set_name, str(clip), i, rig, args.frames, args.seed * 1000 + i * 10 + RIG_SEED[rig], **noise)

    layout: dict = {}
    jobs: list[Job] = []

    def add(job: Job) -> Job:
        if job not in jobs:
            jobs.append(job)
        return job

    if "I" in args.tables:
        layout["I"] = [(cams, [add(Job(scene(i, "rich"), "default", _norm_cams(cams))) for i in range(len(clips))])
                       for cams in TABLE_I_SUBSETS]
    if "II" in args.tables:
        rows = []
        cut = args.authors_frames if 0 < args.authors_frames < args.frames else None
        for cams in TABLE_II_SUBSETS:
            variants = [("default", None), ("known", None), ("no_prior", None)]
            if args.authors_frames > 0:
                variants += [("authors", cut)] + ([("default", cut)] if cut else [])
            for var, frames in variants:
                rows.append((cams, var, frames,
                             [add(Job(scene(i, "rich"), var, _norm_cams(cams), frames)) for i in range(len(clips))]))
            if cams == ALL8 and not args.no_peer:
                rows.append((cams, "peer", None, [add(Job(scene(i, "rich"), "peer")) for i in range(len(clips))]))
        layout["II"] = rows
    if "robustness" in args.tables:
        layout["robustness"] = {}
        for rig in args.robust_rigs:
            rows = [("baseline", None, [add(Job(scene(i, rig), "default")) for i in range(len(clips))])]
            for factor, levels in SWEEP.items():
                for level in levels:
                    noise = {factor: level}
                    if factor == "noise_px":  # the pixel-noise sweep is of the gaussian model
                        noise["noise_model"] = "gaussian"
                    rows.append((factor, level, [add(Job(scene(i, rig, **noise), "default")) for i in range(len(clips))]))
            layout["robustness"][rig] = rows
    # the slow authors' fits last, so everything else is there first
    jobs.sort(key=lambda j: j.variant == "authors")
    return jobs, layout


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------
def shrink(cfg, factor: int) -> None:
    """Divide every phase's iterations by ``factor`` (``--quick``)."""
    for stage in (cfg.chunks, cfg.stitched, cfg.final):
        for ph in stage.phases:
            ph.iters = max(2, ph.iters // factor)
            ph.patience = max(2, min(ph.patience, ph.iters // 2))


def camera_mapping(gt) -> dict[int, str]:
    """The paper's camera numbers -> the rich rig's camera names: its static cameras in order are
    C1..C7, its moving camera C8 (RICH's layout). ValueError for any other layout."""
    names = [str(n) for n in np.asarray(gt["camera_names"]).tolist()]
    moving = np.asarray(gt["moving"], bool)
    static = [n for n, m in zip(names, moving) if not m]
    mov = [n for n, m in zip(names, moving) if m]
    if len(static) != 7 or len(mov) != 1:
        raise ValueError(f"rich rig: expected 7 static + 1 moving camera, got {static} static, {mov} moving")
    return {**{k + 1: n for k, n in enumerate(static)}, 8: mov[0]}


def record(v) -> dict:
    """A ``{"mean", "std", "n"}`` record of one number (the peer's)."""
    ok = v is not None and np.isfinite(v)
    return {"mean": float(v) if ok else None, "std": None, "n": 1 if ok else 0}


def summarize(ev: dict) -> dict:
    """The metrics kept from ``evaluate``'s output."""
    o = ev["overall"]
    rec = {k: o[k] for k in PAPER_METRICS + EXTRA_METRICS}
    rec["scale"] = o["scale"]
    mov = [c for c in ev["cameras"].values() if c["moving"]]
    rec["moving_cam_cm"] = mean_std([c["mcpe_cm"]["mean"] for c in mov if c["mcpe_cm"]["mean"] is not None])
    rec["moving_cam_rad"] = mean_std([c["mcoe_rad"]["mean"] for c in mov if c["mcoe_rad"]["mean"] is not None])
    rec["cameras"] = {n: {"moving": c["moving"], "mcpe_cm": c["mcpe_cm"]["mean"], "mcoe_rad": c["mcoe_rad"]["mean"]}
                      for n, c in ev["cameras"].items()}
    rec["frames_evaluated"] = ev["frames"]["evaluated"]
    return rec


def subject_tracked(scene: Path, gt) -> float:
    """Share of the (camera, frame) pairs with a detection of the subject in which the loaded
    sequence (the tracker's pick among the people of each keypoint file) is the subject."""
    from smartmocap.io.sequence import load_sequence

    obs = np.asarray(gt["kp2d_obs"], np.float64)
    seen = (obs[..., 2] > 0).any(-1)
    same = np.isclose(load_sequence(scene).kp2d_obs, obs, atol=1e-2).all((-1, -2))
    return float(same[seen].mean()) if seen.any() else float("nan")


def _config_hash(cfg) -> str:
    text = json.dumps(dataclasses.asdict(cfg), sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


class Runner:
    def __init__(self, args, work: Path):
        from smartmocap.body.model import load_body_model

        self.args, self.work = args, work
        self.body_model = load_body_model("standin")
        self.scenes: dict[Scene, Path] = {}
        self.known: dict[Scene, Path] = {}
        self.mappings: dict[str, dict[int, str]] = {}

    def scene_dir(self, s: Scene) -> Path:
        if s in self.scenes:
            return self.scenes[s]
        out = self.work / "scenes" / s.name
        spec = json.dumps(dataclasses.asdict(s), sort_keys=True)
        stamp = out / "bench_scene.json"
        if not (self.args.resume and (out / "gt.npz").is_file() and stamp.is_file() and stamp.read_text() == spec):
            make_scene(s.synth_config(out))
            stamp.write_text(spec)
        self.scenes[s] = out
        return out

    def known_dir(self, s: Scene) -> Path:
        if s not in self.known:
            self.known[s] = BF.with_known_cameras(self.scene_dir(s), self.work / "scenes" / (s.name + "_known"))
        return self.known[s]

    def run(self, job: Job) -> dict:
        scene = self.scene_dir(job.scene)
        gt_all = load_result(scene / "gt.npz")
        names = None
        if job.scene.rig == "rich":
            mapping = camera_mapping(gt_all)
            self.mappings[job.scene.name] = mapping
            if job.cams is not None:
                names = [mapping[c] for c in job.cams]
        elif job.cams is not None:
            raise ValueError("camera subsets by the paper's numbers exist for the rich rig only")
        if job.variant == "peer":
            t0 = time.time()
            p = BF.peer_mvg(scene, self.args.seed)
            if p is None:
                raise ValueError("the peer needs two or more static cameras")
            rec = {k: record(p.get(k)) for k in ("w_mpjpe_cm", "moving_cam_cm", "moving_cam_rad")}
            rec["sim_mcpe_cm"], rec["sim_mcoe_rad"] = record(p.get("mcpe_cm")), record(p.get("mcoe_rad"))
            rec["scale"] = p.get("scale")
            return {**rec, "s_per_frame": p["s_per_frame"], "wall_s": time.time() - t0,
                    "frames_fitted": int(len(gt_all["frame_ids"]))}
        seq = self.known_dir(job.scene) if job.variant == "known" else scene
        out = self.work / "fits" / job.name
        cfg = BF.fit_config(job.variant, seq, out, self.args.config)
        if self.args.quick:
            shrink(cfg, 100 if job.variant == "authors" else 10)
        cfg.cameras = names
        cfg.frames = None if job.frames is None else f"0:{job.frames}"
        cfg.device = self.args.device
        cfg.validate()
        key = {"job": job.name, "config": _config_hash(cfg)}
        stamp = out / "bench_fit.json"
        if self.args.resume and stamp.is_file() and (out / "result.npz").is_file():
            old = json.loads(stamp.read_text())
            if old.get("key") == key:
                return old["record"]
        t0 = time.time()
        fit(cfg)
        secs = time.time() - t0
        est = load_result(out / "result.npz")
        gt = match_truth(est, gt_all, out / "result.npz", scene / "gt.npz")
        ev = evaluate(est, gt, self.body_model, skip=SKIP_FRAMES, static_cameras_only=True)
        sim = BF.summarize_fit(est, gt)  # one similarity over all frames' joints (benchmarks/fit.py)
        T = int(len(est["frame_ids"]))
        rec = {**summarize(ev), "s_per_frame": secs / T, "wall_s": secs, "frames_fitted": T,
               "cameras_fitted": [str(n) for n in np.asarray(est["camera_names"]).tolist()],
               "sim_mcpe_cm": record(sim["mcpe_cm"]), "sim_mcoe_rad": record(sim["mcoe_rad"])}
        if job.scene.distractor:
            rec["subject_tracked"] = subject_tracked(scene, gt_all)
        stamp.write_text(json.dumps({"key": key, "record": rec}, indent=1) + "\n")
        return rec


# ---------------------------------------------------------------------------------------------
# Aggregation and tables
# ---------------------------------------------------------------------------------------------
def combine(recs: list[dict | None]) -> dict:
    """Mean over clips of the per-clip means; std pooled over every clip's samples (frames)."""
    v = [r for r in recs if r and r.get("mean") is not None]
    if not v:
        return {"mean": None, "std": None, "n": 0, "clips": 0}
    m = np.array([r["mean"] for r in v], np.float64)
    n = np.array([max(int(r.get("n") or 1), 1) for r in v], np.float64)
    s = np.array([r.get("std") or 0.0 for r in v], np.float64)
    M = float(m.mean())
    pooled = float(np.sqrt((n * (s ** 2 + (m - M) ** 2)).sum() / n.sum()))
    return {"mean": M, "std": pooled, "n": int(n.sum()), "clips": len(v), "clip_std": float(m.std())}


def aggregate(jobs: list[Job], results: dict[str, dict]) -> dict:
    recs = [results.get(j.name, {}) for j in jobs]
    ok = [r for r in recs if "error" not in r and r]
    keys = PAPER_METRICS + EXTRA_METRICS + ("moving_cam_cm", "moving_cam_rad", "sim_mcpe_cm", "sim_mcoe_rad")
    out = {k: combine([r.get(k) for r in ok]) for k in keys}
    sc = [r["scale"] for r in ok if r.get("scale") is not None]
    out["scale"] = float(np.mean(sc)) if sc else None
    spf = [r["s_per_frame"] for r in ok if "s_per_frame" in r]
    out["s_per_frame"] = float(np.mean(spf)) if spf else None
    tr = [r["subject_tracked"] for r in ok if "subject_tracked" in r]
    out["subject_tracked"] = float(np.mean(tr)) if tr else None
    out["clips_ok"], out["clips"] = len(ok), len(jobs)
    out["errors"] = [results[j.name]["error"].splitlines()[-1] for j in jobs if "error" in results.get(j.name, {})]
    return out


def _num(v, d: int) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.{d}f}"


def _cell(r: dict, d: int, pm: bool = True) -> str:
    if r is None or r.get("mean") is None:
        return "-"
    if pm and r.get("std") is not None and r.get("n", 0) > 1:
        return f"{r['mean']:.{d}f} ± {r['std']:.{d}f}"
    return _num(r["mean"], d)


def metric_cells(a: dict) -> list[str]:
    return [_cell(a["mcpe_cm"], 2, False), _cell(a["mcoe_rad"], 3, False), _cell(a["mpe_cm"], 2),
            _cell(a["moe_rad"], 3), _cell(a["ra_mpjpe_cm"], 2), _cell(a["mpvpe_cm"], 2), _cell(a["w_mpjpe_cm"], 2)]


def _moving(a: dict) -> str:
    cm, rad = a["moving_cam_cm"]["mean"], a["moving_cam_rad"]["mean"]
    return "-" if cm is None else f"{_num(cm, 1)} / {_num(rad, 3)}"


def _clips_note(a: dict) -> str:
    return "" if a["clips_ok"] == a["clips"] else f" ({a['clips_ok']}/{a['clips']} clips)"


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def paper_block(rows, first: str) -> list[str]:
    out = [_row([first] + list(METRIC_HEAD[:6])), "|" + "---|" * 7]
    for label, mcpe, mcoe, *rest in rows:
        out.append(_row([label, f"{mcpe:.2f}", f"{mcoe:.2f}"] + [f"{m:.2f} ± {s:.2f}" for m, s in rest]))
    return out


def table_i(layout, results, mapping: dict | None) -> tuple[list[str], list[dict]]:
    head = _row(["cameras", "rig cameras"] + list(METRIC_HEAD) + ["C8 (moving) cm / rad", "s/frame"])
    lines, rows = [head, "|" + "---|" * 11], []
    for cams, jobs in layout:
        a = aggregate(jobs, results)
        rig_cams = ",".join(str(mapping[str(c)]) for c in cams) if mapping else "?"
        lines.append(_row([subset_label(cams) + _clips_note(a), rig_cams] + metric_cells(a)
                          + [_moving(a), _num(a["s_per_frame"], 2)]))
        rows.append({"cameras": subset_label(cams), "paper_cameras": list(cams), **a})
    return lines, rows


def table_ii(layout, results, frames: int) -> tuple[list[str], list[dict]]:
    head = _row(["method", "cameras", "frames"] + list(METRIC_HEAD) + ["MCPE cm / MCOE rad, similarity-aligned¹",
                                                                        "s/frame"])
    lines, rows = [head, "|" + "---|" * 12], []
    for cams, var, cut, jobs in layout:
        a = aggregate(jobs, results)
        label = VARIANT_LABEL[var] + (" (same cut)" if var == "default" and cut else "")
        fr = f"0-{cut - 1}" if cut else f"all ({frames})"
        cells = metric_cells(a)
        if var == "peer":  # no body: cameras and keypoint W-MPJPE only
            cells = ["-"] * 6 + [cells[6] + "²"]
        sim = f"{_num(a['sim_mcpe_cm']['mean'], 2)} / {_num(a['sim_mcoe_rad']['mean'], 3)}"
        lines.append(_row([label + _clips_note(a), subset_label(cams), fr] + cells + [sim, _num(a["s_per_frame"], 2)]))
        rows.append({"method": var, "cameras": subset_label(cams), "frames": cut or frames, **a})
    return lines, rows


def _level(factor: str, level) -> str:
    if factor == "distractor":
        return "on" if level else "off"
    if factor == "noise_px":
        return f"{level:g} px"
    if factor == "noise_model":
        return str(level)
    return f"{100 * level:g} %"


def table_robust(layout, results) -> tuple[list[str], list[dict], list[str]]:
    head = _row(["factor", "level"] + list(METRIC_HEAD) + ["moving cams cm / rad", "s/frame"])
    lines, rows = [head, "|" + "---|" * 11], []
    by_factor: dict[str, list[tuple]] = {}
    for factor, level, jobs in layout:
        a = aggregate(jobs, results)
        if factor == "baseline":
            lab = ("defaults", ", ".join(f"{FACTOR_LABEL[f]} {_level(f, v)}" for f, v in DEFAULT_NOISE.items()
                                         if not (f == "noise_px" and DEFAULT_NOISE["noise_model"] != "gaussian")))
        else:
            is_default = level == DEFAULT_NOISE[factor] and (factor != "noise_px" or DEFAULT_NOISE["noise_model"] == "gaussian")
            lab = (FACTOR_LABEL[factor], _level(factor, level) + (" (default)" if is_default else ""))
            by_factor.setdefault(factor, []).append((level, a))
        lines.append(_row([lab[0], lab[1] + _clips_note(a)] + metric_cells(a) + [_moving(a), _num(a["s_per_frame"], 2)]))
        rows.append({"factor": factor, "level": level, **a})
    summary = []
    for factor, pts in by_factor.items():
        (l0, a0), (l1, a1) = pts[0], pts[-1]
        parts = [f"{name} {_num(a0[k]['mean'], d)} → {_num(a1[k]['mean'], d)}"
                 for k, name, d in (("w_mpjpe_cm", "W-MPJPE", 1), ("mpe_cm", "MPE", 1), ("moe_rad", "MOE", 3),
                                    ("ra_mpjpe_cm", "RA-MPJPE", 1), ("mpvpe_cm", "MPVPE", 1),
                                    ("mcpe_cm", "MCPE", 1), ("mcoe_rad", "MCOE", 3))]
        if a1.get("subject_tracked") is not None:
            parts.append(f"the tracker kept the subject in {100 * a1['subject_tracked']:.1f} % of the (camera, frame) "
                         "pairs where it was detected")
        summary.append(f"- {FACTOR_LABEL[factor]} {_level(factor, l0)} → {_level(factor, l1)}: " + ", ".join(parts))
    return lines, rows, summary


def machine() -> str:
    from smartmocap.demo import cpu_name

    cpu = cpu_name()
    gpu = f", GPU {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else ""
    return (f"{cpu}, {os.cpu_count()} cores visible, {torch.get_num_threads()} torch threads{gpu}, "
            f"torch {torch.__version__}, Python {platform.python_version()}")


def commit() -> str:
    run = lambda *a: subprocess.run(["git", *a], capture_output=True, text=True, cwd=ROOT).stdout.strip()  # noqa: E731
    sha = run("rev-parse", "--short", "HEAD") or "unknown"
    dirty = run("status", "--porcelain", "--untracked-files=no")
    return sha + (" + uncommitted changes" if dirty else "")


def markdown(res: dict, layout: dict, results: dict, args) -> tuple[str, dict]:
    cfg = res["config"]
    tables: dict = {}
    L = ["## The paper's tables on synthetic scenes (`benchmarks/paper_tables.py`)", ""]
    if args.quick:
        L += ["**`--quick` smoke test: 1 clip, 40 frames, iterations / 10 (authors / 100). Not a measurement.**", ""]
    L += [f"Machine: {res['machine']}. Commit `{res['commit']}`. {res['fits']} fits in "
          f"{res['runtime_s'] / 60:.1f} min ({res['date']}).", "", "```", res["command"], "```", "",
          "Scenes: `smartmocap synth` (BODY_25, " + f"{cfg['frames']} frames, "
          + f"default detections: the {DEFAULT_NOISE['noise_model']} noise model, {100 * DEFAULT_NOISE['drop']:g} % dropped, "
          f"{100 * DEFAULT_NOISE['outliers']:g} % outliers, no distractor) of held-out Bandai-Namco clips, "
          "one scene per clip and rig: " + "; ".join(f"{k}: {', '.join(v)}" for k, v in cfg["clip_names"].items())
          + ". Body model: the stand-in. Fits: `smartmocap/fitting/default.yaml` unless the row says otherwise. "
          "Metrics: `smartmocap/eval/metrics.py` `evaluate` (paper section IV-B; canonical frames at the first "
          f"evaluated frame, the first {SKIP_FRAMES} frames skipped; MCPE / MCOE over the static cameras only, as "
          "the paper's Table I). Each figure is the mean over clips; `±` is the std over all evaluated frames of "
          "all clips (MPVPE: over vertices). W-MPJPE: one similarity over all frames' joints. s/frame: wall time "
          "of the fit / frames fitted.", "",
          "**Ours are not the paper's data.** The paper's figures (reference blocks below) are on RICH: real "
          "footage, real detections, SMPL. Ours are synthetic scenes rendered from Bandai-Namco mocap "
          "(retargeted to the stand-in body) with simulated detections, so the two are not comparable one to one.",
          ""]
    if "I" in layout or "II" in layout:
        maps = {json.dumps(v) for v in res["camera_mappings"].values()}
        m = res["camera_mappings"][next(iter(res["camera_mappings"]))] if res["camera_mappings"] else None
        L += ["Camera mapping (rich rig -> the paper's numbering): "
              + (", ".join(f"C{k} = `{v}`" for k, v in sorted(m.items(), key=lambda kv: int(kv[0])))
                 if m else "(no rich scene ran)")
              + " (C1-C7 the rig's static cameras in order, C8 its handheld moving camera, as RICH's camera 8; "
              + ("the same on every scene)." if len(maps) <= 1 else "NOT the same on every scene: see the JSON)."), ""]
    if "I" in layout:
        lines, rows = table_i(layout["I"], results, m)
        tables["I"] = rows
        L += ["### Table I analogue: camera subsets of the rich rig (default schedule)", ""] + lines + [
            "", "C8 (moving): the moving camera's errors, which the paper could not measure (RICH has no truth "
            "for it) and which MCPE / MCOE leave out as in the paper.", "",
            "Reference, the paper's Table I (RICH, real data):", ""] + paper_block(PAPER_TABLE_I, "cameras") + [""]
    if "II" in layout:
        lines, rows = table_ii(layout["II"], results, cfg["frames"])
        tables["II"] = rows
        L += ["### Table II analogue: monocular and 8 cameras, against the oracle, no prior, the authors' "
              "schedule and the peer", ""] + lines + [""]
        if args.authors_frames > 0 and args.authors_frames < cfg["frames"]:
            spf = {(r["method"], r["cameras"], r["frames"]): r["s_per_frame"] for r in rows}
            ratios = [f"{spf[('authors', c, args.authors_frames)] / spf[('default', c, args.authors_frames)]:.0f}x "
                      f"({c})" for c in (subset_label(x) for x in TABLE_II_SUBSETS)
                      if spf.get(("authors", c, args.authors_frames)) and spf.get(("default", c, args.authors_frames))]
            L += [f"The authors' schedule is slow by design (here {', '.join(ratios) or '-'} the default's time per "
                  f"frame on the same cut), so it was fitted on the first {args.authors_frames} frames of each scene "
                  "only; `default (same cut)` is the default on that cut, its fair comparison.", ""]
        L += ["¹ The static cameras' mean centre and orientation errors after one similarity transform (with "
              "scale) over all frames that maps the fit's joints onto the true ones (`benchmarks/fit.py` "
              "`summarize_fit`, the fitter benchmark's convention), for the peer its triangulated keypoints "
              "(it has no body, hence no canonical frame and no paper-metric MCPE / MCOE): the column where the "
              "peer and the fits are compared alike. ² W-MPJPE over the peer's triangulated BODY_25 keypoints, "
              "not SMPL joints. The peer needs two or more static cameras, so it has no monocular row. Oracle: "
              "the true cameras held fixed (its MCPE / MCOE are not 0: the canonical frames come from each "
              "sequence's own body at the first evaluated frame).", "",
              "Reference, the paper's Table II (RICH, real data; GLAMR and HuMoR as reported there):", ""]
        L += paper_block(PAPER_TABLE_II, "method") + [""]
    if "robustness" in layout:
        tables["robustness"] = {}
        for rig, rl in layout["robustness"].items():
            lines, rows, summary = table_robust(rl, results)
            tables["robustness"][rig] = rows
            L += [f"### Robustness: {rig} rig, one factor at a time (default schedule, all cameras)", ""] + lines + [
                "", "From the lowest to the highest level of each factor:", ""] + summary + [""]
    failed = [(n, r["error"].splitlines()[-1]) for n, r in results.items() if "error" in r]
    if failed:
        L += [f"Failed fits ({len(failed)}):", ""] + [f"- `{n}`: {e}" for n, e in failed] + [""]
    return "\n".join(L) + "\n", tables


# ---------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, action="append", help="processed clip folder (repeatable)")
    ap.add_argument("--clips", type=int, default=1, help="held-out clips per folder")
    ap.add_argument("--frames", type=int, default=150, help="frames per scene")
    ap.add_argument("--tables", nargs="+", default=list(TABLES), choices=TABLES)
    ap.add_argument("--robust-rigs", nargs="+", default=["phones"], choices=list(RIG_SEED),
                    help="rigs of the robustness sweep")
    ap.add_argument("--authors-frames", type=int, default=50,
                    help="fit the authors' schedule on the first N frames only (0: leave it out)")
    ap.add_argument("--no-peer", action="store_true", help="leave out the multi-view geometry peer")
    ap.add_argument("--config", type=Path, default=BF.DEFAULT_CONFIG, help="the fit config of the default rows")
    ap.add_argument("--device", default="cpu", help="device of the fits (cpu, cuda)")
    ap.add_argument("--threads", type=int, default=int(os.environ.get("OMP_NUM_THREADS", "2")),
                    help="torch threads (default: $OMP_NUM_THREADS, else 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workdir", type=Path, default=None, help="scenes and fits (default: a new temporary folder)")
    ap.add_argument("--resume", action="store_true", help="reuse the scenes and fits already in --workdir")
    ap.add_argument("--quick", action="store_true",
                    help="smoke test: 1 clip, 40 frames, iterations / 10 (authors / 100, on 30 frames)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--md", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.quick:
        args.data, args.clips, args.frames = args.data[:1], 1, 40
        args.authors_frames = min(args.authors_frames, 30) if args.authors_frames else 0
    if args.frames <= SKIP_FRAMES or (0 < args.authors_frames <= SKIP_FRAMES):
        ap.error(f"--frames and --authors-frames must exceed the {SKIP_FRAMES} skipped frames")

    torch.set_num_threads(args.threads)
    t_all = time.time()
    work = Path(args.workdir or tempfile.mkdtemp(prefix="bench_paper_tables_"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"workdir: {work}", file=sys.stderr)
    sets: dict[str, list[Path]] = {}
    for folder in args.data:
        split, clips = BF.held_out(folder, args.clips, args.seed)
        sets[f"{folder.name}:{split}"] = clips
    jobs, layout = plan(sets, args)
    runner = Runner(args, work)
    results: dict[str, dict] = {}
    bar = tqdm(jobs, desc="fits", unit="fit")
    for job in bar:
        bar.set_postfix_str(f"{job.scene.rig} {job.variant} {subset_label(job.cams)}"
                            + (f" first {job.frames}" if job.frames else ""), refresh=True)
        try:
            results[job.name] = runner.run(job)
        except Exception as e:  # one bad fit does not stop the others
            results[job.name] = {"error": "".join(traceback.format_exception(e)).strip()}
            tqdm.write(f"FAILED {job.name}: {type(e).__name__}: {e}", file=sys.stderr)
    bar.close()
    cmd = "python " + " ".join(shlex.quote(a) for a in ([str(Path(sys.argv[0]))] + (sys.argv[1:] if argv is None else argv)))
    res = {"config": {"data": [str(d) for d in args.data], "clips": args.clips, "frames": args.frames,
                      "tables": args.tables, "robust_rigs": args.robust_rigs, "authors_frames": args.authors_frames,
                      "config": str(args.config), "seed": args.seed, "quick": args.quick, "device": args.device,
                      "clip_names": {k: [p.stem for p in v] for k, v in sets.items()}},
           "machine": machine(), "commit": commit(), "command": cmd, "date": time.strftime("%Y-%m-%d"),
           "camera_mappings": {k: {str(c): n for c, n in m.items()} for k, m in runner.mappings.items()},
           "fits": len(jobs), "runtime_s": time.time() - t_all, "workdir": str(work)}
    md, tables = markdown(res, layout, results, args)
    res["tables"] = tables
    res["runs"] = {j.name: {"scene": dataclasses.asdict(j.scene), "variant": j.variant,
                            "cameras": list(j.cams) if j.cams else None, "frames": j.frames, **results[j.name]}
                   for j in jobs}
    print(md)
    if args.md:
        args.md.write_text(md)
    if args.json:
        args.json.write_text(json.dumps(res, indent=1, default=str) + "\n")
    return 1 if any("error" in r for r in results.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
