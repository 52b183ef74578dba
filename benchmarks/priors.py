"""Benchmark of the learned priors (not a test): reconstruction, discrimination of implausible
motion and poses, denoising with the prior energy, plausibility of samples, against baselines.

    python benchmarks/priors.py --data data/bandai_processed [--data data/bandai2_processed]
        [--motion PATH] [--pose PATH] [--baseline-motion [NAME=]PATH] [--baseline-pose [NAME=]PATH]
        [--energy KIND] [--all-clips] [--max-windows 512] [--json out.json] [--md out.md]

Defaults to the shipped weights (``smartmocap/assets/``). Pieces live in
``smartmocap/priors/evaluate.py`` (corruptions, AUC, denoising, plausibility, PCA code) and
``smartmocap/priors/energy.py`` (the energies).

Evaluation clips, per ``--data`` folder: its TEST split when it has one (clip stems matching the
main motion checkpoint's ``test_clips``, or ``--test-clips``, default ``dataset-2_*_00[123]``),
else its validation split (the checkpoint's ``val_fraction``, ``split_seed``, ``val_pool``;
old checkpoints without ``val_pool``/``test_clips`` mean ``["*"]``/``[]``), or every clip with
``--all-clips``. Windows: every ``--stride``-th start of those clips, a seeded subsample of at
most ``--max-windows`` (seeded per folder name). Training windows (reconstruction gap, PCA fit)
come from the folders' training splits, restricted to the folders the main checkpoint's config
``data`` names when it names any of them (at most ``--train-clips`` clips, ``--pca-windows``
windows, seeded).

Floor convention (``--floor``): clips are re-floored with the mean-shape body
(``MotionWindowDataset(refloor=True)``) for models trained that way; ``auto`` decides per
checkpoint: its config's ``refloor`` if present, else re-floored iff the config has ``val_pool``
(written by the training code that re-floors; older checkpoints such as the first shipped prior
were trained on clips floored with each clip's own shape, 3-4 cm lower).

Figures (per evaluation set and model):

- reconstruction of decode(mu): MPJPE (cm, 22 joints, canonical frame), orientation (deg), root
  (cm), root-relative MPJPE (cm); the PCA code of the same size likewise;
- discrimination: every window scored real and corrupted (evaluate.py ``clip_windows``: 2 cm
  jitter per coordinate, 1 m/s slide in a random heading, floating 10 cm, sunk 5 cm, 3x speed,
  frames 7-16 holding frame 7 then the motion continuing as it was). ``paired`` = share of
  windows whose own corrupted copy scores higher (ties half); ``paired_moved`` = the same over the
  windows the corruption moved by more than 2 cm MPJPE (``moved_share`` of them; a freeze of a
  still pose changes nothing); ``auc`` = ROC AUC corrupted vs real over all windows (unpaired);
  for every energy kind (energy.py ``ENERGY_KINDS``; PCA: ``code``, ``rec``, ``rec_code``);
- denoising: ``--denoise-windows`` real windows with 3 cm jitter per coordinate plus a 0.5 m/s
  slide; minimize ``sum ||p - p_noisy||^2 / (3 cm)^2 + w E(x)`` with 100 Adam steps (i) over the
  features (``features``, lr 0.01) and (ii) over the joint rotations (6D) and root translation
  posed by the stand-in body with the mean shape (``parameters``, lr 0.01, started at the true
  rotations and the noisy root). ``w`` is the best of ``--denoise-weights`` ON THE SAME WINDOWS
  (an optimistic choice); ``parameters.w0_cm`` is the parameter fit without prior (w = 0).
  ``reduction`` = 1 - after / before MPJPE;
- samples: ``--samples`` decoded N(0, I) latents (seeded) and the zero latent, against the real
  windows: ground penetration, foot contact, foot skating (cm/s), joint acceleration (m/s^2),
  bone-length spread within a window (cm), root travel and height;
- pose VAE: geodesic error (deg) of decode(mu) of ``--pose-frames`` frames, and discrimination of
  knee bent backwards 30 deg, elbow 30 deg past straight (a random side each) and one random
  joint given a uniformly random rotation, per energy kind (energy.py ``POSE_ENERGY_KINDS``).

JSON (``--json``) layout, every number a float::

    config: {...}                         # arguments, folders, splits, floor per model
    runtime_s
    motion: {...}                         # main motion model on the FIRST --data folder
    pose: {...}                           # main pose model on the FIRST --data folder
    baselines: {<name>: {motion: {...}, pose: {...}}}   # baselines on the first folder ("pca")
    datasets: {<folder name>: {split, clips, windows, corruption: {<c>: {changed_cm, moved_share}},
               motion: {...}, pose: {...}, baselines: {<name>: {motion, pose}}}}

    motion: checkpoint, floor, energy (main kind), mpjpe_cm, rot_deg, root_cm, rootrel_mpjpe_cm,
            train_mpjpe_cm, typical_energy.<kind> (median on real windows),
            discrimination.<corruption>.{auc, paired, paired_moved}      # main kind
            discrimination_by_kind.<kind>.<corruption>.{auc, paired, paired_moved}
            denoise.{energy, before_cm, after_cm, reduction, weight}      # main kind, features
            denoise.parameters.{before_cm, after_cm, reduction, weight, w0_cm}
            denoise_by_kind.<kind>.{features: {...}, parameters: {...}}
            samples.{skate_cm_s, accel_m_s2, bone_spread_cm, penetration_frames_pct, ...}
            samples_zero.{...}, real.{...}                                  # same statistics
            samples_ratio.{skate_cm_s, accel_m_s2}                          # samples / real
    pose:   checkpoint, energy, geodesic_deg, geodesic_deg_p95,
            discrimination.<corruption>.{auc, paired}, discrimination_by_kind.<kind>.<corruption>

``--md`` writes the markdown tables for benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from smartmocap.body.model import load_body_model
from smartmocap.body.motion import features_to_positions, features_to_rotations, motion_features
from smartmocap.body.skeleton import NUM_BODY_JOINTS
from smartmocap.data.clips import find_clips
from smartmocap.data.poses import PoseFrameDataset
from smartmocap.data.windows import MotionWindowDataset, assign_splits
from smartmocap.geometry.rotations import axis_angle_to_matrix
from smartmocap.priors import DEFAULT_MOTION_PRIOR, DEFAULT_POSE_PRIOR, MotionVAE, PoseVAE
from smartmocap.priors import evaluate as ev
from smartmocap.priors.energy import (
    DEFAULT_ENERGY,
    ENERGY_KINDS,
    POSE_ENERGY_KINDS,
    motion_energies,
    motion_energy,
    pose_energy,
)
from smartmocap.priors.losses import motion_errors, pose_errors_deg

DATASET2_TEST = "dataset-2_*_00[123]"
POSE_CORRUPTIONS = ("knee_backwards", "elbow_hyperextended", "random_joint")
MOVED_CM = 2.0  # a corruption "moved" a window when its MPJPE to the real one exceeds this
PCA_MAIN_KIND = "rec"


# ---------------------------------------------------------------------------------------------
# models
# ---------------------------------------------------------------------------------------------


class MotionModel:
    """A motion prior to benchmark: a MotionVAE or a PCA code, with its floor convention."""

    def __init__(self, name: str, vae: MotionVAE | None = None, pca: ev.PCACode | None = None,
                 refloor: bool = True, checkpoint: str = ""):
        self.name, self.vae, self.pca, self.refloor, self.checkpoint = name, vae, pca, refloor, checkpoint

    @property
    def kinds(self) -> tuple[str, ...]:
        return ENERGY_KINDS if self.vae is not None else ev.PCA_ENERGY_KINDS

    @property
    def main_kind(self) -> str:
        return DEFAULT_ENERGY if self.vae is not None else PCA_MAIN_KIND

    def energy_fn(self, kind: str):
        if self.vae is not None:
            return lambda x: motion_energy(x, self.vae, kind)
        return lambda x: self.pca.energy(x, kind)

    @torch.no_grad()
    def energies(self, x: torch.Tensor, batch: int = 256) -> dict[str, torch.Tensor]:
        """Every kind's energy of windows ``x (W, 25, 22, 9)`` -> ``{kind: (W,)}``."""
        out: dict[str, list[torch.Tensor]] = {k: [] for k in self.kinds}
        for i in range(0, x.shape[0], batch):
            xb = x[i:i + batch]
            if self.vae is not None:
                for k, v in motion_energies(xb, self.vae, self.kinds).items():
                    out[k].append(v)
            else:
                for k in self.kinds:
                    out[k].append(self.pca.energy(xb, k))
        return {k: torch.cat(v) if v else torch.zeros(0) for k, v in out.items()}

    @torch.no_grad()
    def reconstruct(self, x: torch.Tensor, batch: int = 256) -> torch.Tensor:
        parts = []
        for i in range(0, x.shape[0], batch):
            xb = x[i:i + batch]
            parts.append(self.vae.decode(self.vae.mu(xb)) if self.vae is not None else self.pca.reconstruct(xb))
        return torch.cat(parts)


def floor_of(model_cfg: dict | None, mode: str) -> bool:
    """Whether a checkpoint's model was trained on re-floored windows (see the module doc)."""
    if mode != "auto":
        return mode == "refloor"
    tc = model_cfg or {}
    if "refloor" in tc:
        return bool(tc["refloor"])
    return "val_pool" in tc


def parse_named(spec: str) -> tuple[str, Path]:
    """``NAME=PATH`` or ``PATH`` (name = the file's stem, or its folder's name for weights.pt)."""
    if "=" in spec:
        name, path = spec.split("=", 1)
        return name, Path(path)
    p = Path(spec)
    return (p.parent.name if p.stem in ("weights", "best", "last") else p.stem), p


# ---------------------------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------------------------


class EvalSet:
    """The evaluation clips of one folder, loaded lazily per floor convention."""

    def __init__(self, name: str, paths: list, split: str, body_model, window: int):
        self.name, self.paths, self.split, self.body_model, self.window = name, paths, split, body_model, window
        self._ds: dict[bool, MotionWindowDataset] = {}
        self.index: list[tuple[int, torch.Tensor]] = []  # per clip: window starts

    def ds(self, refloor: bool) -> MotionWindowDataset:
        if refloor not in self._ds:
            self._ds[refloor] = MotionWindowDataset(self.paths, self.body_model, window=self.window, refloor=refloor)
        return self._ds[refloor]

    def choose_windows(self, stride: int, max_windows: int, generator: torch.Generator) -> None:
        """Window starts: every ``stride``-th, then a seeded subsample of ``max_windows``."""
        ds = self.ds(True)
        allw = [(c, s) for c in range(len(ds.paths))
                for s in range(0, ds.joints_w[c].shape[0] - self.window + 1, stride)]
        if max_windows and len(allw) > max_windows:
            keep = torch.randperm(len(allw), generator=generator)[:max_windows].sort().values.tolist()
            allw = [allw[i] for i in keep]
        per: dict[int, list[int]] = {}
        for c, s in allw:
            per.setdefault(c, []).append(s)
        self.index = [(c, torch.tensor(v)) for c, v in sorted(per.items())]

    @property
    def num_windows(self) -> int:
        return sum(len(s) for _, s in self.index)

    def windows(self, refloor: bool, corruption: str | None = None, seed: int = 0) -> torch.Tensor:
        """Real or corrupted windows ``(W, 25, 22, 9)``; NaN rows where a corruption drops one."""
        ds = self.ds(refloor)
        g = torch.Generator().manual_seed(seed)
        parts = []
        for c, starts in self.index:
            x, kept = ev.clip_windows(ds.joints_w[c], ds.R_global_w[c], starts, self.window, corruption, g)
            full = torch.full((starts.shape[0], self.window, NUM_BODY_JOINTS, 9), float("nan"))
            full[kept] = x
            parts.append(full)
        return torch.cat(parts)

    def truth_parameters(self, refloor: bool, n: int, generator: torch.Generator):
        """``n`` seeded windows with their canonical parameters: ``joints (n, T, 22, 3)``,
        ``global_orient (n, T, 3, 3)``, ``body_pose (n, T, 21, 3, 3)``, ``transl (n, T, 3)`` and
        the global joint orientations ``(n, T, 22, 3, 3)``."""
        ds = self.ds(refloor)
        flat = [(c, int(s)) for c, st in self.index for s in st]
        pick = torch.randperm(len(flat), generator=generator)[:n].sort().values.tolist()
        J, R, BP = [], [], []
        for i in pick:
            c, s = flat[i]
            item = ds.window_at(c, s)
            x = item["x"]
            J.append(features_to_positions(x))
            R.append(features_to_rotations(x))
            BP.append(axis_angle_to_matrix(item["body_pose"]))
        J, R, BP = torch.stack(J), torch.stack(R), torch.stack(BP)
        rest = self.body_model.rest_joints(torch.zeros(1, self.body_model.num_betas))[0, 0]
        transl = J[:, :, 0] - rest.to(J)
        return J, R[:, :, 0], BP, transl, R


def make_eval_sets(folders: list[Path], cfg: dict, test_patterns: list[str], all_clips: bool,
                   body_model, window: int) -> tuple[list[EvalSet], list[Path]]:
    """Evaluation sets (one per folder) and the training clips of all folders."""
    sets, train = [], []
    vf, seed = float(cfg.get("val_fraction", 0.2)), int(cfg.get("split_seed", 0))
    pool = list(cfg.get("val_pool", ["*"]))
    for folder in folders:
        paths = find_clips(folder)
        sp = assign_splits(paths, vf, seed, pool, test_patterns)
        train += sp["train"]
        if all_clips:
            chosen, split = paths, "all"
        elif sp["test"]:
            chosen, split = sp["test"], "test"
        else:
            chosen, split = sp["val"], "val"
        if not chosen:
            raise SystemExit(f"error: {folder}: no evaluation clips (split {split}); try --all-clips")
        sets.append(EvalSet(folder.name, chosen, split, body_model, window))
    return sets, train


# ---------------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------------


def reconstruction(model: MotionModel, x: torch.Tensor) -> dict[str, float]:
    xr = model.reconstruct(x)
    p, a = motion_errors(xr, x)
    pr, pt = features_to_positions(xr), features_to_positions(x)
    root = (pr[..., 0, :] - pt[..., 0, :]).norm(dim=-1) * 100.0
    rel = ((pr - pr[..., :1, :]) - (pt - pt[..., :1, :])).norm(dim=-1) * 100.0
    return {"mpjpe_cm": float(p.mean()), "rot_deg": float(a.mean()), "root_cm": float(root.mean()),
            "rootrel_mpjpe_cm": float(rel.mean())}


def discrimination(real: dict[str, torch.Tensor], corrupt: dict[str, dict[str, torch.Tensor]],
                   moved: dict[str, torch.Tensor]) -> dict[str, dict[str, dict[str, float]]]:
    """``{kind: {corruption: {auc, paired, paired_moved}}}``."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for k, er in real.items():
        out[k] = {}
        for c, ec in corrupt.items():
            m = moved[c]
            out[k][c] = {"auc": ev.roc_auc(er, ec[k]), "paired": ev.paired_share(er, ec[k]),
                         "paired_moved": ev.paired_share(er[m], ec[k][m]) if bool(m.any()) else float("nan")}
    return out


def noisy_copy(J: torch.Tensor, generator: torch.Generator, sigma: float, slide_m_s: float) -> torch.Tensor:
    d = ev.horizontal_directions(J.shape[0], generator, J.dtype)
    return ev.jitter(ev.slide(J, slide_m_s * d), sigma, generator)


def denoise(model: MotionModel, kind: str, truth, args, seed: int, bar) -> dict[str, Any]:
    """Denoising figures of one energy kind (see the module doc)."""
    J, go, bp, tr, Rg = truth
    g = torch.Generator().manual_seed(seed)
    Jn = noisy_copy(J, g, args.denoise_sigma, args.denoise_slide)
    x_noisy = motion_features(Rg, Jn)  # truth's canonical frame; positions noisy
    before = float(ev.mpjpe_cm(Jn, J).mean())
    grid = list(args.denoise_weights)
    n, G = J.shape[0], len(grid)
    w = torch.tensor(grid, dtype=J.dtype).repeat_interleave(n)  # (G * n,)
    energy = model.energy_fn(kind)
    res: dict[str, Any] = {}
    # (i) features
    r = ev.denoise_features(x_noisy.repeat(G, 1, 1, 1), energy, w, args.denoise_sigma, args.denoise_steps, 0.01)
    err = ev.mpjpe_cm(r.joints, J.repeat(G, 1, 1, 1)).reshape(G, n).mean(1)
    bar.update(1)
    b = int(err.argmin())
    res["features"] = {"before_cm": before, "after_cm": float(err[b]), "weight": grid[b],
                       "reduction": 1.0 - float(err[b]) / before,
                       "by_weight_cm": {f"{gw:g}": float(e) for gw, e in zip(grid, err)}}
    # (ii) parameters (w = 0 included as the fit without prior)
    gridp = [0.0] + grid
    wp = torch.tensor(gridp, dtype=J.dtype).repeat_interleave(n)
    Gp = len(gridp)
    trn = tr + (Jn[:, :, 0] - J[:, :, 0])  # noisy root
    rp = ev.denoise_parameters(model_body(args), go.repeat(Gp, 1, 1, 1), bp.repeat(Gp, 1, 1, 1, 1),
                               trn.repeat(Gp, 1, 1), Jn.repeat(Gp, 1, 1, 1), energy, wp,
                               args.denoise_sigma, args.denoise_steps, 0.01)
    errp = ev.mpjpe_cm(rp.joints, J.repeat(Gp, 1, 1, 1)).reshape(Gp, n).mean(1)
    bar.update(1)
    bi = 1 + int(errp[1:].argmin())
    res["parameters"] = {"before_cm": before, "after_cm": float(errp[bi]), "weight": gridp[bi],
                         "reduction": 1.0 - float(errp[bi]) / before, "w0_cm": float(errp[0]),
                         "by_weight_cm": {f"{gw:g}": float(e) for gw, e in zip(gridp, errp)}}
    return res


_BODY: dict[str, Any] = {}


def model_body(args) -> Any:
    if "bm" not in _BODY:
        _BODY["bm"] = load_body_model("standin")
    return _BODY["bm"]


def pose_figures(model: PoseVAE, frames: torch.Tensor, seed: int) -> dict[str, Any]:
    with torch.no_grad():
        err = pose_errors_deg(model.decode_matrot(model.mu(frames)), frames)
        g = torch.Generator().manual_seed(seed)
        side = torch.randint(0, 2, (frames.shape[0],), generator=g).bool()
        knee = torch.where(side[:, None, None], ev.hyperextend(frames, "left_knee"),
                           ev.hyperextend(frames, "right_knee"))
        elbow = torch.where(side[:, None, None], ev.hyperextend(frames, "left_elbow"),
                            ev.hyperextend(frames, "right_elbow"))
        rnd, _ = ev.random_joint_rotation(frames, g)
        sets = {"knee_backwards": knee, "elbow_hyperextended": elbow, "random_joint": rnd}
        real = {k: pose_energy(frames, model, k) for k in POSE_ENERGY_KINDS}
        by_kind = {k: {c: {"auc": ev.roc_auc(real[k], pose_energy(p, model, k)),
                           "paired": ev.paired_share(real[k], pose_energy(p, model, k))}
                       for c, p in sets.items()} for k in POSE_ENERGY_KINDS}
    return {"frames": int(frames.shape[0]), "geodesic_deg": float(err.mean()),
            "geodesic_deg_p95": float(torch.quantile(err.reshape(-1).double(), 0.95)),
            "typical_energy": {k: float(v.median()) for k, v in real.items()},
            "discrimination_by_kind": by_kind}


# ---------------------------------------------------------------------------------------------
# markdown
# ---------------------------------------------------------------------------------------------


def _f(v: Any, nd: int = 2) -> str:
    return "nan" if not isinstance(v, (int, float)) or not math.isfinite(v) else f"{v:.{nd}f}"


def markdown(out: dict) -> str:
    L: list[str] = []
    cors = list(ev.MOTION_CORRUPTIONS)
    for dname, d in out["datasets"].items():
        models = [("main", d["motion"])]
        models += [(n, b["motion"]) for n, b in d.get("baselines", {}).items() if "motion" in b]
        L += [f"### {dname} ({d['split']} split: {d['clips']} clips, {d['windows']} windows)", "",
              "| motion model | MPJPE cm | orientation deg | root cm | root-relative cm | training clips MPJPE cm |",
              "|---|---|---|---|---|---|"]
        for n, m in models:
            L.append(f"| {n} | {_f(m['mpjpe_cm'])} | {_f(m['rot_deg'])} | {_f(m['root_cm'])} | "
                     f"{_f(m['rootrel_mpjpe_cm'])} | {_f(m.get('train_mpjpe_cm', float('nan')))} |")
        L += ["", "Discrimination, paired share / ROC AUC (paired share over the windows the corruption "
              "moved by > 2 cm in brackets):", "",
              "| model | energy | " + " | ".join(cors) + " |", "|---|---|" + "---|" * len(cors)]
        for n, m in models:
            for k, row in m["discrimination_by_kind"].items():
                L.append(f"| {n} | {k}{' (main)' if k == m['energy'] else ''} | " + " | ".join(
                    f"{_f(row[c]['paired'], 3)} ({_f(row[c]['paired_moved'], 3)}) / {_f(row[c]['auc'], 3)}"
                    for c in cors) + " |")
        cd = d["corruption"]
        L.append("| | corruption moves windows by (cm) / share moved > 2 cm | " + " | ".join(
            f"{_f(cd[c]['changed_cm'], 1)} / {_f(cd[c]['moved_share'], 2)}" for c in cors) + " |")
        L += ["", "Denoising (3 cm jitter + 0.5 m/s slide; w picked on these windows):", "",
              "| model | energy | before cm | features: after cm (w) | reduction | parameters: no prior cm | "
              "after cm (w) | reduction |", "|---|---|---|---|---|---|---|---|"]
        for n, m in models:
            for k, r in m.get("denoise_by_kind", {}).items():
                f_, p_ = r["features"], r["parameters"]
                L.append(f"| {n} | {k} | {_f(f_['before_cm'])} | {_f(f_['after_cm'])} ({f_['weight']:g}) | "
                         f"{_f(100 * f_['reduction'], 0)} % | {_f(p_['w0_cm'])} | "
                         f"{_f(p_['after_cm'])} ({p_['weight']:g}) | {_f(100 * p_['reduction'], 0)} % |")
        cols = ["penetration_frames_pct", "penetration_depth_cm", "foot_contact_pct", "skate_cm_s",
                "accel_m_s2", "bone_spread_cm", "root_travel_cm", "root_height_cm"]
        L += ["", "Plausibility:", "", "| motion | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
        L.append("| real windows | " + " | ".join(_f(d["motion"]["real"][c]) for c in cols) + " |")
        for n, m in models:
            if "samples" in m:
                L.append(f"| {n}: zero latent | " + " | ".join(_f(m["samples_zero"][c]) for c in cols) + " |")
                L.append(f"| {n}: {out['config']['samples']} samples | "
                         + " | ".join(_f(m["samples"][c]) for c in cols) + " |")
        poses = [("main", d.get("pose"))] + [(n, b.get("pose")) for n, b in d.get("baselines", {}).items()]
        poses = [(n, p) for n, p in poses if p]
        if poses:
            L += ["", "| pose model | frames | geodesic deg | 95th pct | energy | "
                  + " | ".join(POSE_CORRUPTIONS) + " |",
                  "|---|---|---|---|---|" + "---|" * len(POSE_CORRUPTIONS)]
            for n, p in poses:
                for k, row in p["discrimination_by_kind"].items():
                    L.append(f"| {n} | {p['frames']} | {_f(p['geodesic_deg'])} | {_f(p['geodesic_deg_p95'])} | {k} | "
                             + " | ".join(f"{_f(row[c]['paired'], 3)} / {_f(row[c]['auc'], 3)}"
                                          for c in POSE_CORRUPTIONS) + " |")
        L.append("")
    return "\n".join(L)


# ---------------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, type=Path, action="append",
                    help="folder of processed .npz clips (repeatable)")
    ap.add_argument("--all-clips", action="store_true",
                    help="evaluate every clip of each folder, not its held-out split")
    ap.add_argument("--test-clips", action="append", default=None,
                    help="glob of test clip stems (repeatable; default: the checkpoint's test_clips, "
                         f"else {DATASET2_TEST!r})")
    ap.add_argument("--motion", type=Path, default=DEFAULT_MOTION_PRIOR, help="motion prior checkpoint")
    ap.add_argument("--pose", type=Path, default=DEFAULT_POSE_PRIOR, help="pose prior checkpoint")
    ap.add_argument("--baseline-motion", action="append", default=[], metavar="[NAME=]PATH",
                    help="another motion prior to compare (repeatable)")
    ap.add_argument("--baseline-pose", action="append", default=[], metavar="[NAME=]PATH",
                    help="another pose prior to compare (repeatable; same NAME as a motion baseline groups them)")
    ap.add_argument("--no-pca", action="store_true", help="skip the PCA baseline")
    ap.add_argument("--pca-windows", type=int, default=3000,
                    help="training windows the PCA is fitted on (seeded subsample)")
    ap.add_argument("--energy", action="append", choices=ENERGY_KINDS, default=None,
                    help="energy kind(s) to denoise with; the first is reported at the main keys "
                         f"(default {DEFAULT_ENERGY}); "
                         "discrimination is reported for every kind")
    ap.add_argument("--floor", choices=("auto", "refloor", "import"), default="auto",
                    help="floor convention of the windows per model (see above)")
    ap.add_argument("--stride", type=int, default=5, help="window start stride")
    ap.add_argument("--max-windows", type=int, default=512,
                    help="seeded subsample of evaluation windows per folder (0: all)")
    ap.add_argument("--train-windows", type=int, default=256,
                    help="training windows for the reconstruction gap (0: skip)")
    ap.add_argument("--train-clips", type=int, default=300, help="seeded subsample of training clips loaded (0: all)")
    ap.add_argument("--denoise-windows", type=int, default=16, help="windows denoised per folder (0: skip)")
    ap.add_argument("--denoise-steps", type=int, default=100)
    ap.add_argument("--denoise-weights", type=float, nargs="+", default=[1e3, 1e4, 1e5, 1e6, 1e7],
                    help="grid of prior weights w")
    ap.add_argument("--denoise-sigma", type=float, default=0.03,
                    help="jitter std per coordinate (m), also the data term's sigma")
    ap.add_argument("--denoise-slide", type=float, default=0.5, help="slide speed (m/s) of the noisy copy")
    ap.add_argument("--samples", type=int, default=256, help="random latents to decode")
    ap.add_argument("--pose-frames", type=int, default=4000,
                    help="seeded subsample of held-out frames for the pose VAE")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, help="write every figure here")
    ap.add_argument("--md", type=Path, help="write the markdown tables here")
    args = ap.parse_args(argv)
    t0 = time.time()
    torch.set_num_threads(args.threads)
    body_model = model_body(args)
    kinds_denoise = args.energy or [DEFAULT_ENERGY]

    # ---- models
    main_vae = MotionVAE.load(args.motion)
    mcfg = main_vae.train_config or {}
    motions = [MotionModel("main", main_vae, refloor=floor_of(mcfg, args.floor), checkpoint=str(args.motion))]
    for spec in args.baseline_motion:
        n, p = parse_named(spec)
        vae = MotionVAE.load(p)
        motions.append(MotionModel(n, vae, refloor=floor_of(vae.train_config, args.floor), checkpoint=str(p)))
    poses = [("main", args.pose)] + [parse_named(s) for s in args.baseline_pose]
    test_patterns = args.test_clips or list(mcfg.get("test_clips") or [DATASET2_TEST])
    window = main_vae.cfg.frames

    sets, train_paths = make_eval_sets(args.data, mcfg, test_patterns, args.all_clips, body_model, window)
    for s in sets:  # each folder's own seeded subsample, whatever else is evaluated
        s.choose_windows(args.stride, args.max_windows, torch.Generator().manual_seed(args.seed + zlib.crc32(s.name.encode())))
    # training clips of the main model: those in the folders its config trained on, when named
    trained_on = {Path(p).name for p in ([mcfg["data"]] if isinstance(mcfg.get("data"), str) else mcfg.get("data") or [])}
    if any(p.parent.name in trained_on for p in train_paths):
        train_paths = [p for p in train_paths if p.parent.name in trained_on]

    # training windows: reconstruction gap and the PCA fit
    x_train: dict[bool, torch.Tensor] = {}
    n_train = max(args.train_windows, 0 if args.no_pca else args.pca_windows)
    if args.train_clips and len(train_paths) > args.train_clips:  # bound the loading time
        keep = torch.randperm(len(train_paths), generator=torch.Generator().manual_seed(args.seed + 6))
        train_paths = [train_paths[i] for i in sorted(keep[:args.train_clips].tolist())]
    if train_paths and n_train:
        tr_set = EvalSet("train", train_paths, "train", body_model, window)
        tr_set.choose_windows(2, n_train, torch.Generator().manual_seed(args.seed + 1))
        for fl in sorted({m.refloor for m in motions} | {True}):
            x_train[fl] = tr_set.windows(fl)
    if not args.no_pca and x_train:
        pca = ev.PCACode.fit(x_train[True], main_vae.cfg.latent)
        motions.append(MotionModel("pca", pca=pca, refloor=True, checkpoint=f"PCA k={pca.components.shape[0]}"))

    n_steps = len(sets) * (len(motions) * (1 + 2 * len(kinds_denoise) * bool(args.denoise_windows)) + len(poses))
    bar = tqdm(total=n_steps, desc="priors benchmark", unit="step", file=sys.stderr)
    out: dict[str, Any] = {"config": {
        "data": [str(d) for d in args.data], "all_clips": args.all_clips, "test_clips": test_patterns,
        "stride": args.stride, "max_windows": args.max_windows, "samples": args.samples, "seed": args.seed,
        "denoise": {"windows": args.denoise_windows, "steps": args.denoise_steps, "weights": args.denoise_weights,
                    "sigma_m": args.denoise_sigma, "slide_m_s": args.denoise_slide, "energies": kinds_denoise},
        "models": {m.name: {"checkpoint": m.checkpoint, "refloor": m.refloor} for m in motions},
        "train_clips": len(train_paths), "train_windows": int(next(iter(x_train.values())).shape[0]) if x_train else 0,
        "pose_models": {n: str(p) for n, p in poses}}, "datasets": {}}

    for si, s in enumerate(sets):
        d: dict[str, Any] = {"split": s.split, "clips": len(s.paths), "windows": s.num_windows, "corruption": {}}
        cache: dict[bool, dict[str | None, torch.Tensor]] = {}
        for fl in sorted({m.refloor for m in motions}):
            cache[fl] = {None: s.windows(fl)}
            for ci, c in enumerate(ev.MOTION_CORRUPTIONS):
                cache[fl][c] = s.windows(fl, c, seed=args.seed * 100 + ci)
        ref = cache[True] if True in cache else next(iter(cache.values()))
        moved = {}
        for c in ev.MOTION_CORRUPTIONS:
            ch = ev.mpjpe_cm(features_to_positions(ref[c]), features_to_positions(ref[None]))
            moved[c] = torch.nan_to_num(ch, nan=0.0) > MOVED_CM
            d["corruption"][c] = {"changed_cm": float(ch[torch.isfinite(ch)].mean()),
                                  "moved_share": float(moved[c].double().mean()),
                                  "kept_share": float(torch.isfinite(ch).double().mean())}
        truth = {fl: s.truth_parameters(fl, args.denoise_windows, torch.Generator().manual_seed(args.seed + 2))
                 for fl in cache} if args.denoise_windows else {}
        reports: dict[str, dict[str, Any]] = {}
        for m in motions:
            xs = cache[m.refloor]
            x_real = xs[None]
            rep: dict[str, Any] = {"checkpoint": m.checkpoint, "floor": "refloor" if m.refloor else "import",
                                   "energy": m.main_kind if m.vae is None else kinds_denoise[0]}
            rep.update(reconstruction(m, x_real))
            if m.refloor in x_train and args.train_windows and m.name != "pca":
                xt = x_train[m.refloor]
                pick = torch.linspace(0, xt.shape[0] - 1, min(args.train_windows, xt.shape[0])).round().long()
                rep["train_mpjpe_cm"] = reconstruction(m, xt[pick])["mpjpe_cm"]
            real = m.energies(x_real)
            corrupt = {c: m.energies(torch.nan_to_num(xs[c], nan=0.0)) for c in ev.MOTION_CORRUPTIONS}
            for c in ev.MOTION_CORRUPTIONS:  # dropped windows -> NaN scores, ignored by the rankings
                bad = ~torch.isfinite(xs[c]).all(-1).all(-1).all(-1)
                for k in corrupt[c]:
                    corrupt[c][k][bad] = float("nan")
            rep["typical_energy"] = {k: float(v.median()) for k, v in real.items()}
            rep["discrimination_by_kind"] = discrimination(real, corrupt, moved)
            rep["discrimination"] = rep["discrimination_by_kind"][rep["energy"]]
            levels = ev.foot_levels(x_real)
            rep["real"] = ev.plausibility(x_real, levels)
            if m.vae is not None:
                with torch.no_grad():
                    zero = m.vae.decode(torch.zeros(1, m.vae.cfg.latent))
                    smp = m.vae.sample(args.samples, torch.Generator().manual_seed(args.seed))
                rep["samples_zero"] = ev.plausibility(zero, levels)
                rep["samples"] = ev.plausibility(smp, levels)
                rep["samples_ratio"] = {k: rep["samples"][k] / max(rep["real"][k], 1e-9)
                                        for k in ("skate_cm_s", "accel_m_s2")}
            bar.update(1)
            if args.denoise_windows:
                ks = kinds_denoise if m.vae is not None else ["rec", "rec_code", "code"][:len(kinds_denoise)]
                rep["denoise_by_kind"] = {k: denoise(m, k, truth[m.refloor], args, args.seed + 3, bar) for k in ks}
                main_d = rep["denoise_by_kind"][ks[0]]
                feats = {k: v for k, v in main_d["features"].items() if k != "by_weight_cm"}
                rep["denoise"] = {"energy": ks[0], **feats, "parameters": main_d["parameters"]}
            reports[m.name] = rep
        d["motion"] = reports["main"]
        d["baselines"] = {n: {"motion": r} for n, r in reports.items() if n != "main"}
        # pose VAE
        pframes = None
        for n, p in poses:
            pm = PoseVAE.load(p)
            if pframes is None:
                fr = PoseFrameDataset.from_clips(s.paths).body_pose
                g = torch.Generator().manual_seed(args.seed + 4)
                if args.pose_frames and fr.shape[0] > args.pose_frames:
                    fr = fr[torch.randperm(fr.shape[0], generator=g)[:args.pose_frames].sort().values]
                pframes = fr
            pr = {"checkpoint": str(p), "energy": "mu2", **pose_figures(pm, pframes, args.seed + 5)}
            pr["discrimination"] = pr["discrimination_by_kind"]["mu2"]
            if n == "main":
                d["pose"] = pr
            else:
                d["baselines"].setdefault(n, {})["pose"] = pr
            bar.update(1)
        out["datasets"][s.name] = d
        if si == 0:
            out["motion"], out["pose"] = d["motion"], d.get("pose")
            out["baselines"] = d["baselines"]
    bar.close()
    out["runtime_s"] = time.time() - t0
    md = markdown(out)
    print(md)
    print(f"({out['runtime_s']:.0f} s)")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    if args.md:
        args.md.write_text(md + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
